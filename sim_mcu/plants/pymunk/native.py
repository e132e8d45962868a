"""build/plant_pymunk.so (sim_mcu/plants/csrc/pymunk.c), the substep in C: its state struct, loaded once a
process, and the chipmunk functions it is handed.

The C substep calls chipmunk (inside pymunk's cffi module) through function pointers taken with
cffi's addressof; these are the functions pymunk's Body properties and Space.step wrap. They are
pymunk internals, valid for the version requirements.lock pins (7.3.1); the plant's tests fail on
one that moved them.
"""

from __future__ import annotations

import ctypes
import functools

from pymunk._chipmunk_cffi import ffi as _ffi
from pymunk._chipmunk_cffi import lib as _cp

from model.config_file import REPO_ROOT
from sim_mcu.plants.clib import load

LIBRARY = REPO_ROOT / "build" / "plant_pymunk.so"
ABI_VERSION = 3  # sim_mcu/plants/csrc/pymunk.h PP_ABI_VERSION

# pp_plant_t's function pointers, in order, and the chipmunk function each one is
CHIPMUNK = (
    ("body_get_angle", "cpBodyGetAngle"),
    ("body_get_angular_velocity", "cpBodyGetAngularVelocity"),
    ("body_get_velocity", "cpBodyGetVelocity"),
    ("body_get_position", "cpBodyGetPosition"),
    ("body_set_force", "cpBodySetForce"),
    ("body_set_torque", "cpBodySetTorque"),
    ("space_step", "cpSpaceStep"),
)
_CONSTANTS = """wheel_radius_m half_axle_m gear_ratio c_long c_lat caster_pivot_m caster_trail_m
    caster_swivel caster_c_eff caster_rolling rotor_at_wheel_kgm2 wheel_kgm2 coulomb_Nm half_gap_rad
    damping torque_gain limit_V dead_V dist_amp dist_freq_rad_s max_substep_s xg_m inv_m inv_i
    load_caster_N load_wheel_N push_f_N push_t_Nm limit_wheel_N limit_caster_N floor_mu next_change_s"""
_double2 = ctypes.c_double * 2
_int2 = ctypes.c_int32 * 2

# Python's step for a dt that meets an event: 0, or 1 (PP_FAILED) when it raised (the plant keeps
# the error)
STEP_IN_PIECES = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_double)


class PlantState(ctypes.Structure):
    """pp_plant_t (sim_mcu/plants/csrc/pymunk.h)."""

    _fields_ = [
        ("space", ctypes.c_void_p),
        ("body", ctypes.c_void_p),
        *((field, ctypes.c_void_p) for field, _ in CHIPMUNK),
        ("step_in_pieces", ctypes.c_void_p),
        *((name, ctypes.c_double) for name in _CONSTANTS.split()),
        ("load_Nm", _double2),
        ("patches", ctypes.POINTER(ctypes.c_double)),
        ("t_s", ctypes.c_double),
        ("beta_rad", ctypes.c_double),
        ("w", _double2),
        ("wm", _double2),
        ("th_w", _double2),
        ("phi_m", _double2),
        ("u_r_V", ctypes.c_double),
        ("u_l_V", ctypes.c_double),
        ("drive_Nm", _double2),
        ("h_s", ctypes.c_double),
        ("hw", (ctypes.c_double * 4) * 4),
        ("z_over_i", ctypes.c_double * 3),
        ("k_engaged", ctypes.c_double),
        ("k_wheel", ctypes.c_double),
        ("k_motor", ctypes.c_double),
        ("tyre_slips", ctypes.c_int32),
        ("caster_loaded", ctypes.c_int32),
        ("n_patches", ctypes.c_int32),
        ("have_voltages", ctypes.c_int32),
        ("engaged", _int2),
        ("massless", _int2),
        ("side", _int2),
        ("sigma", _int2),
    ]


@functools.cache
def library() -> ctypes.CDLL:
    """build/plant_pymunk.so, loaded once a process (it keeps no state of its own)."""
    lib = load(LIBRARY, "pp_abi_version", ABI_VERSION)
    if lib.pp_struct_size() != ctypes.sizeof(PlantState):
        raise OSError(
            f"{LIBRARY}: its state is {lib.pp_struct_size()} bytes, this plant's "
            f"{ctypes.sizeof(PlantState)}: run `make firmware`"
        )
    state_p = ctypes.POINTER(PlantState)
    lib.pp_step.argtypes = [state_p, ctypes.c_double, ctypes.c_double, ctypes.c_double]
    lib.pp_step.restype = ctypes.c_int
    lib.pp_integrate.argtypes = [state_p, ctypes.c_double, ctypes.c_double]
    lib.pp_integrate.restype = ctypes.c_int
    lib.pp_hypot.argtypes = [ctypes.c_double, ctypes.c_double]
    lib.pp_hypot.restype = ctypes.c_double
    lib.pp_solve5.argtypes = [ctypes.POINTER((ctypes.c_double * 6) * 5), ctypes.POINTER(ctypes.c_double * 5)]
    lib.pp_solve5.restype = None
    return lib


def address(cdata) -> int:
    """The address a cffi pointer holds, for a ctypes c_void_p."""
    return int(_ffi.cast("uintptr_t", cdata))


def wire_chipmunk(state: PlantState, cp_space, cp_body) -> None:
    """Give the C substep chipmunk's functions, the space and the chassis body."""
    state.space, state.body = address(cp_space), address(cp_body)
    for field, function in CHIPMUNK:
        setattr(state, field, address(_ffi.addressof(_cp, function)))
