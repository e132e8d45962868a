"""Gaussian elimination for the substep's five contact forces."""

from __future__ import annotations


def solve5(rows: list[tuple[float, ...]]) -> list[float]:
    """x with a·x = b for five unknowns; rows: [a_i0, ..., a_i4, b_i] each (the list is reordered).

    Gaussian elimination with partial pivoting: the pivot is the first row with the largest
    |entry|, and each elimination leaves the remaining rows without their first column. Unrolled
    because it runs every substep; `if f` skips a row with nothing to eliminate.
    """
    # unknown 0
    piv, big = 0, abs(rows[0][0])
    for i in (1, 2, 3, 4):
        mag = abs(rows[i][0])
        if mag > big:
            piv, big = i, mag
    if piv:
        rows[0], rows[piv] = rows[piv], rows[0]
    a00, a01, a02, a03, a04, b0 = rows[0]
    inv = 1.0 / a00
    rest = []
    for o0, o1, o2, o3, o4, ob in rows[1:]:
        f = o0 * inv
        rest.append(
            (o1 - f * a01, o2 - f * a02, o3 - f * a03, o4 - f * a04, ob - f * b0)
            if f
            else (o1, o2, o3, o4, ob)
        )
    # unknown 1
    piv, big = 0, abs(rest[0][0])
    for i in (1, 2, 3):
        mag = abs(rest[i][0])
        if mag > big:
            piv, big = i, mag
    if piv:
        rest[0], rest[piv] = rest[piv], rest[0]
    a11, a12, a13, a14, b1 = rest[0]
    inv = 1.0 / a11
    rows = rest
    rest = []
    for o1, o2, o3, o4, ob in rows[1:]:
        f = o1 * inv
        rest.append((o2 - f * a12, o3 - f * a13, o4 - f * a14, ob - f * b1) if f else (o2, o3, o4, ob))
    # unknown 2
    piv, big = 0, abs(rest[0][0])
    for i in (1, 2):
        mag = abs(rest[i][0])
        if mag > big:
            piv, big = i, mag
    if piv:
        rest[0], rest[piv] = rest[piv], rest[0]
    a22, a23, a24, b2 = rest[0]
    inv = 1.0 / a22
    rows = rest
    rest = []
    for o2, o3, o4, ob in rows[1:]:
        f = o2 * inv
        rest.append((o3 - f * a23, o4 - f * a24, ob - f * b2) if f else (o3, o4, ob))
    # unknown 3, and 4 from the last row
    (a33, a34, b3), (o3, o4, ob) = rest
    if abs(o3) > abs(a33):
        (a33, a34, b3), (o3, o4, ob) = (o3, o4, ob), (a33, a34, b3)
    f = o3 * (1.0 / a33)
    if f:
        o4, ob = o4 - f * a34, ob - f * b3
    # back substitution, the last unknown first; each row subtracts its known terms in order
    x4 = ob / o4
    x3 = (b3 - a34 * x4) / a33
    x2 = (b2 - a23 * x3 - a24 * x4) / a22
    x1 = (b1 - a12 * x2 - a13 * x3 - a14 * x4) / a11
    x0 = (b0 - a01 * x1 - a02 * x2 - a03 * x3 - a04 * x4) / a00
    return [x0, x1, x2, x3, x4]
