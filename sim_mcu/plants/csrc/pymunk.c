/* The rigid-body plant's substep (pymunk.h).
 *
 * Normal loads (plant.py): W = m·9.81 on three points; the caster, whose wheel touches the floor
 * L_c = pivot − trail ahead of the axle, carries W·x_g/L_c, each wheel half of the rest.
 *
 * Tyre (right wheel at body y = −R, left at +R, both along body x). Slips, m/s:
 *     s_long = r·ω_wheel − (ground speed of the contact point along the wheel)
 *     s_lat  = −(sideways ground speed of the contact point)
 *     F0 = (C_long·s_long, C_lat·s_lat),   F = F0 · μN·tanh(|F0|/μN)/|F0|
 * stiff and linear for small slip, |F| → μ·N (friction circle) for large. μ is the floor's, or a
 * patch's under the contact. Without [tyre]: C = rigid_N_s_per_m and no limit.
 *
 * Caster: pivot at x = +pivot, wheel trailing it by e at angle β to the body axis, massless,
 * swivel damping c_s. The floor's sideways force on its wheel and the swivel balance, e·F = −c_s·β',
 * which with a tyre C_c on the wheel gives F = −c_eff·w (tanh-saturating at μ·N_c),
 * c_eff = C_c·c_s/(c_s + C_c·e²), β' = −e·F/c_s, w the sideways speed of the chassis point under
 * the caster wheel: the wheel turns into its direction of travel with a time constant ≈ e/speed
 * and pushes sideways meanwhile. Rolling resistance −c_rr·N_c·tanh(u/1 mm/s) acts along it.
 *
 * Drive trains, per wheel in wheel units (motor angle/N, rotor inertia J_R = N²·J_rotor):
 *     u_eff = sign(u_s)·max(0, |u_s| − u_dead),  u_s = clamp(u, ±limit_V)    dead zone, saturation
 *     motor torque = (N·KT/Ra)·u_eff − (N²·KT·Kb/Ra)·ω_motor                    (21), no inductance
 *     friction (motor side): −τ_c·sign(ω_motor) (stuck while |torque| <= τ_c) − b_v·ω_motor
 *     gear closed: (J_R + J_w)·ω' = motor torque + friction − r·F_long − τ_load
 *     gear open (|motor angle/N − wheel angle| < backlash/2): J_R·ω_motor' = motor torque +
 *     friction, J_w·ω_wheel' = −r·F_long − τ_load
 * τ_load is the scenario's load at the wheel's axle (+ against forward rotation), on the wheel's
 * side of the backlash: it closes the gear on its driving side, and a massless free wheel
 * (J_w = 0, gear open) balances it with its tyre, r·F_long = −τ_load.
 * The teeth part when the torque through them would pull, and meet in a plastic impact (one
 * shared speed, momentum kept). The encoder is on the motor shaft.
 *
 * The substep: five contact forces (right long, right lat, left long, left lat, caster lat; F = 0
 * without a loaded caster), each with a direction e_k = (ex, ey, z = r × e about the centre of
 * gravity) and w_k = (ex/m, ey/m, z/I). The chassis' mobility over h is h·(e_j·w_k) and its
 * velocity after the explicit loads alone pred_j = vel_j + h·(e_j·(gx/m, gy/m, gt/I)). The tyre
 * curves linearised at the current slip, the drives' implicit-Euler equations and the mobility
 * form one linear system; stuck/sliding drives and open/closed gears are guessed from the last
 * substep and revised until consistent (MAX_MODE_PASSES). The forces then go to chipmunk, which
 * steps the chassis (semi-implicit Euler, the velocity update the solve predicted) and resolves
 * wall contacts. Everything is implicit, so the stiff parts (tyres up to 1e7 N·s/m, the drive's
 * 2.8 ms time constant, a bare wheel in the dead band) are unconditionally stable. */
#include <math.h>

#include "pymunk.h"
#include "substeps.h"

/* How many times one substep may revise its guess of which drives stick or which gears are open. */
#define MAX_MODE_PASSES 6
/* Speed below which the caster's rolling resistance fades out (tanh), m/s. */
#define ROLLING_SMOOTHING_M_S 1e-3

int pp_abi_version(void)
{
    return PP_ABI_VERSION;
}

uint32_t pp_struct_size(void)
{
    return (uint32_t)sizeof(pp_plant_t);
}

/* --- CPython's math.hypot for two coordinates -------------------------------------------------
 * Python's hypot is not C's: it scales by a power of two, squares and sums without loss (an exact
 * product by fma, an exact sum by two-sum), takes the root and corrects it once. Reproduced step
 * for step, as CPython 3.11 (the version requirements.lock's environment runs) computes it, so
 * that the forces are the floats the pinned trajectories hold (CPython's hypot, not libm's). */

static double pp_norm(double a, double b, double max)
{
    int max_e;
    double scale, csum = 1.0, frac1 = 0.0, frac2 = 0.0, h, x, hi, lo, sum;
    double v[2];
    int i;
    v[0] = a;
    v[1] = b;
    frexp(max, &max_e);
    if (max_e < -1023) {
        /* max below 2^-1024, where 2^-max_e would overflow: 3.11 divides by max instead */
        double frac = 0.0, old;
        for (i = 0; i < 2; i++) {
            x = v[i] / max;
            x = x * x;
            old = csum;
            csum += x;
            frac += (old - csum) + x;
        }
        return max * sqrt(csum - 1.0 + frac);
    }
    scale = ldexp(1.0, -max_e);
    for (i = 0; i < 2; i++) {
        x = v[i] * scale;
        hi = x * x;
        lo = fma(x, x, -hi);
        sum = csum + hi;
        frac2 += (csum - sum) + hi;
        csum = sum;
        frac1 += lo;
    }
    h = sqrt(csum - 1.0 + (frac1 + frac2));
    hi = -h * h;
    lo = fma(-h, h, -hi);
    sum = csum + hi;
    frac2 += (csum - sum) + hi;
    csum = sum;
    frac1 += lo;
    x = csum - 1.0 + (frac1 + frac2);
    h += x / (2.0 * h);
    return h / scale;
}

double pp_hypot(double x, double y)
{
    double a = fabs(x), b = fabs(y), max = 0.0;
    int nan = 0;
    if (isnan(a)) {
        nan = 1;
    } else if (a > max) {
        max = a;
    }
    if (isnan(b)) {
        nan = 1;
    } else if (b > max) {
        max = b;
    }
    if (isinf(max)) {
        return max;
    }
    if (nan) {
        return NAN;
    }
    if (max == 0.0) {
        return max;
    }
    return pp_norm(a, b, max);
}

/* --- the linear system --------------------------------------------------------------------- */

/* Gaussian elimination with partial pivoting: the pivot is the first row with the largest
 * |entry|; a row whose factor is 0 is left as it is. */
void pp_solve5(double rows[5][6], double x[5])
{
    double *r[5], f, inv, big, mag;
    int col, i, k, piv;
    for (i = 0; i < 5; i++) {
        r[i] = rows[i];
    }
    for (col = 0; col < 4; col++) {
        double *t;
        piv = col;
        big = fabs(r[col][col]);
        for (i = col + 1; i < 5; i++) {
            mag = fabs(r[i][col]);
            if (mag > big) {
                piv = i;
                big = mag;
            }
        }
        t = r[col];
        r[col] = r[piv];
        r[piv] = t;
        inv = 1.0 / r[col][col];
        for (i = col + 1; i < 5; i++) {
            f = r[i][col] * inv;
            if (f != 0.0) {
                for (k = col + 1; k < 6; k++) {
                    r[i][k] = r[i][k] - f * r[col][k];
                }
            }
        }
    }
    /* back substitution, the last unknown first; each row subtracts its known terms in order */
    for (col = 4; col >= 0; col--) {
        double acc = r[col][5];
        for (k = col + 1; k < 5; k++) {
            acc = acc - r[col][k] * x[k];
        }
        x[col] = acc / r[col][col];
    }
}

/* --- the tyre ------------------------------------------------------------------------------- */

/* The tyre force linearised about the slips, F ≈ b + J·slip: lin = (b_long, b_lat, J_ll, J_lt,
 * J_tl, J_tt); F = F0·μN·tanh(|F0|/μN)/|F0| with F0 = (c_long·s_long, c_lat·s_lat). */
static void tyre_linearisation(const pp_plant_t *p, double s_long, double s_lat, double limit_N, double lin[6])
{
    double ux, uy, k, z, phi, g, th, gx, gy, fx, fy, jxx, jxy, jyx, jyy;
    if (!p->tyre_slips) {
        lin[0] = 0.0;
        lin[1] = 0.0;
        lin[2] = p->c_long;
        lin[3] = 0.0;
        lin[4] = 0.0;
        lin[5] = p->c_lat;
        return;
    }
    ux = p->c_long * s_long;
    uy = p->c_lat * s_lat;
    if (limit_N <= 0.0) {
        fx = fy = jxx = jxy = jyx = jyy = 0.0;
    } else {
        k = pp_hypot(ux, uy);
        z = k / limit_N;
        if (z < 1e-4) {
            /* series: φ = tanh(z)/z ≈ 1 − z²/3, φ'(k)/k ≈ −2/(3 μN²) */
            phi = 1.0 - z * z / 3.0;
            g = -2.0 / (3.0 * limit_N * limit_N);
        } else {
            th = tanh(z);
            phi = th / z;
            g = (1.0 - th * th - phi) / (k * k); /* φ'(k)/k, φ'(k) = (sech²z − φ)/k */
        }
        gx = g * ux;
        gy = g * uy;
        fx = phi * ux;
        fy = phi * uy;
        jxx = (phi + gx * ux) * p->c_long;
        jxy = gx * uy * p->c_lat;
        jyx = gy * ux * p->c_long;
        jyy = (phi + gy * uy) * p->c_lat;
    }
    lin[0] = fx - jxx * s_long - jxy * s_lat;
    lin[1] = fy - jyx * s_long - jyy * s_lat;
    lin[2] = jxx;
    lin[3] = jxy;
    lin[4] = jyx;
    lin[5] = jyy;
}

/* One wheel's two tyre equations as rows [5 force coefficients, right-hand side]: F = b + J·(slip
 * after the substep), slip = (q − ma·F − pred_a, −mb·F − pred_b); ma, mb the longitudinal and
 * lateral mobility rows (ma with the drive's own compliance). The caller adds F's own 1. */
static void tyre_rows(const double lin[6], const double ma[5], const double mb[5], double q, double pred_a,
                      double pred_b, double row_a[6], double row_b[6])
{
    int k;
    for (k = 0; k < 5; k++) {
        row_a[k] = lin[2] * ma[k] + lin[3] * mb[k];
        row_b[k] = lin[4] * ma[k] + lin[5] * mb[k];
    }
    row_a[5] = lin[0] + lin[2] * (q - pred_a) - lin[3] * pred_b;
    row_b[5] = lin[1] + lin[4] * (q - pred_a) - lin[5] * pred_b;
}

/* --- the drive trains ----------------------------------------------------------------------- */

/* Wheel torque at standstill after saturation and dead zone, N·m. */
static double drive_torque(const pp_plant_t *p, double u_V)
{
    double u = u_V < p->limit_V ? u_V : p->limit_V; /* Python's min and max: the first on a tie */
    double mag;
    u = u > -p->limit_V ? u : -p->limit_V;
    mag = fabs(u) - p->dead_V;
    if (mag <= 0.0) {
        return 0.0;
    }
    return p->torque_gain * copysign(mag, u);
}

/* Each drive's implicit-Euler wheel speed in the guessed modes, ω = (A − r·F_long)/K, as
 * (r²/K, r·A/K, K, A); all 0 for a drive stuck by friction and for a massless free wheel. */
static void speed_coefficients(const pp_plant_t *p, double h, double coef[2][4])
{
    double r = p->wheel_radius_m, k_i, a_i;
    int i;
    for (i = 0; i < 2; i++) {
        if (p->engaged[i]) {
            if (p->coulomb_Nm > 0.0 && p->sigma[i] == 0) {
                coef[i][0] = coef[i][1] = coef[i][2] = coef[i][3] = 0.0;
                continue;
            }
            k_i = p->k_engaged;
            a_i = (p->rotor_at_wheel_kgm2 + p->wheel_kgm2) * p->w[i] / h + p->drive_Nm[i] -
                  p->coulomb_Nm * (double)p->sigma[i] - p->load_Nm[i];
        } else if (p->wheel_kgm2 > 0.0) {
            k_i = p->k_wheel;
            a_i = p->wheel_kgm2 * p->w[i] / h - p->load_Nm[i];
        } else {
            coef[i][0] = coef[i][1] = coef[i][2] = coef[i][3] = 0.0;
            continue;
        }
        coef[i][0] = r * r / k_i;
        coef[i][1] = r * a_i / k_i;
        coef[i][2] = k_i;
        coef[i][3] = a_i;
    }
}

/* The wheel speeds after the substep under the forces, and whether the guessed modes (stuck or
 * sliding, gear closed or open) held; those that failed are revised for the next pass. */
static int respond(pp_plant_t *p, double h, double coef[2][4], const double force[5], double w_new[2])
{
    double r = p->wheel_radius_m, jw = p->wheel_kgm2, tau_c = p->coulomb_Nm, f_l, need, gear_torque;
    int consistent = 1, i;
    w_new[0] = coef[0][2] != 0.0 ? (coef[0][3] - r * force[0]) / coef[0][2] : 0.0;
    w_new[1] = coef[1][2] != 0.0 ? (coef[1][3] - r * force[2]) / coef[1][2] : 0.0;
    for (i = 0; i < 2; i++) {
        if (!p->engaged[i]) {
            continue;
        }
        f_l = force[2 * i];
        if (tau_c > 0.0) {
            if (p->sigma[i] == 0) {
                need = (p->rotor_at_wheel_kgm2 + p->wheel_kgm2) * p->w[i] / h + p->drive_Nm[i] - r * f_l -
                       p->load_Nm[i];
                if (fabs(need) > tau_c) { /* the torque friction must hold */
                    p->sigma[i] = need > 0.0 ? 1 : -1;
                    consistent = 0;
                }
            } else if (w_new[i] * (double)p->sigma[i] < 0.0) {
                p->sigma[i] = 0;
                consistent = 0;
            }
        }
        if (p->side[i]) {
            gear_torque = jw * (w_new[i] - p->w[i]) / h + r * f_l + p->load_Nm[i];
            if (gear_torque * (double)p->side[i] < 0.0) { /* the teeth would pull: they part */
                p->engaged[i] = 0;
                p->massless[i] = jw == 0.0;
                p->side[i] = 0;
                consistent = 0;
            }
        }
    }
    return consistent;
}

/* A plastic impact of drive i's teeth on side side_i: the two inertias then share one speed. */
static void teeth_meet(pp_plant_t *p, int i, int side_i)
{
    double jr = p->rotor_at_wheel_kgm2, jw = p->wheel_kgm2, total, common;
    p->th_w[i] = p->phi_m[i] - (double)side_i * p->half_gap_rad;
    total = jr + jw;
    common = total > 0.0 ? (jr * p->wm[i] + jw * p->w[i]) / total : p->w[i];
    p->w[i] = p->wm[i] = common;
    p->engaged[i] = 1;
    p->massless[i] = 0;
    p->side[i] = side_i;
    p->sigma[i] = (common > 0.0) - (common < 0.0);
}

/* Take the solve's wheel speeds and move both drives on by h: a closed gear turns the motor with
 * its wheel, an open one lets the motor run alone (implicit Euler, exact Coulomb stick) until the
 * teeth meet. */
static void advance(pp_plant_t *p, double h, const double w_new[2])
{
    double tau_c = p->coulomb_Nm, a_m, wm, gap;
    int i;
    for (i = 0; i < 2; i++) {
        p->w[i] = w_new[i];
        p->th_w[i] += h * w_new[i];
        if (p->engaged[i]) {
            p->wm[i] = w_new[i];
            p->phi_m[i] += h * w_new[i];
            continue;
        }
        a_m = p->rotor_at_wheel_kgm2 * p->wm[i] / h + p->drive_Nm[i];
        if (a_m > tau_c) {
            wm = (a_m - tau_c) / p->k_motor;
        } else if (a_m < -tau_c) {
            wm = (a_m + tau_c) / p->k_motor;
        } else {
            wm = 0.0;
        }
        p->wm[i] = wm;
        p->phi_m[i] += h * wm;
        gap = p->phi_m[i] - p->th_w[i];
        if (fabs(gap) >= p->half_gap_rad) {
            teeth_meet(p, i, gap > 0.0 ? 1 : -1);
        }
    }
}

/* --- the chassis at the contacts ------------------------------------------------------------ */

/* The constants of substep length h: the chassis' mobility at the wheel contacts (rows and
 * columns right long (1, 0, R), right lat (0, 1, −x_g), left long (1, 0, −R), left lat) and the
 * drives' implicit-Euler stiffnesses. */
static void set_substep(pp_plant_t *p, double h)
{
    double big_r = p->half_axle_m, xg = p->xg_m;
    double e[4][3] = {{1.0, 0.0, big_r}, {0.0, 1.0, -xg}, {1.0, 0.0, -big_r}, {0.0, 1.0, -xg}};
    double wk[4][3];
    int j, k;
    for (k = 0; k < 4; k++) {
        wk[k][0] = e[k][0] * p->inv_m;
        wk[k][1] = e[k][1] * p->inv_m;
        wk[k][2] = e[k][2] * p->inv_i;
    }
    for (j = 0; j < 4; j++) {
        for (k = 0; k < 4; k++) {
            p->hw[j][k] = h * (e[j][0] * wk[k][0] + e[j][1] * wk[k][1] + e[j][2] * wk[k][2]);
        }
    }
    p->z_over_i[0] = wk[0][2];
    p->z_over_i[1] = wk[1][2];
    p->z_over_i[2] = wk[2][2];
    p->k_engaged = (p->rotor_at_wheel_kgm2 + p->wheel_kgm2) / h + p->damping;
    p->k_wheel = p->wheel_kgm2 / h;
    p->k_motor = p->rotor_at_wheel_kgm2 / h + p->damping;
    p->h_s = h;
}

/* Floor friction at a world point: the last patch containing it, else the floor's. */
static double mu_under(const pp_plant_t *p, double x_m, double y_m)
{
    double mu = p->floor_mu;
    const double *patch = p->patches;
    int32_t i;
    for (i = 0; i < p->n_patches; i++, patch += PP_PATCH_DOUBLES) {
        if (patch[0] <= x_m && x_m <= patch[2] && patch[1] <= y_m && y_m <= patch[3]) {
            mu = patch[4];
        }
    }
    return mu;
}

/* The five contact forces and the wheel speeds after the substep, the drives' modes guessed from
 * the last substep and revised until they hold (at most MAX_MODE_PASSES). */
static void solve_contacts(pp_plant_t *p, double h, const double vel[4], const double pred[4],
                           double hw[4][5], const double limits[2], const double row_c[6],
                           double limit_c, double force[5], double w_new[2])
{
    double r = p->wheel_radius_m, rim[2], tyres[2][6], coef[2][4], rows[5][6], ma[5], mag;
    int pass, free_r, free_l, i, k;
    rim[0] = r * p->w[0];
    rim[1] = r * p->w[1];
    for (pass = 0; pass < MAX_MODE_PASSES; pass++) {
        /* a massless free wheel rolls with the ground, r·F_long = −τ_load (0 without a load) */
        free_r = p->massless[0];
        free_l = p->massless[1];
        tyre_linearisation(p, free_r ? 0.0 : rim[0] - vel[0], -vel[1], limits[0], tyres[0]);
        tyre_linearisation(p, free_l ? 0.0 : rim[1] - vel[2], -vel[3], limits[1], tyres[1]);
        speed_coefficients(p, h, coef);
        for (k = 0; k < 5; k++) {
            ma[k] = hw[0][k];
        }
        ma[0] = hw[0][0] + coef[0][0];
        tyre_rows(tyres[0], ma, hw[1], coef[0][1], pred[0], pred[1], rows[0], rows[1]);
        for (k = 0; k < 5; k++) {
            ma[k] = hw[2][k];
        }
        ma[2] = hw[2][2] + coef[1][0];
        tyre_rows(tyres[1], ma, hw[3], coef[1][1], pred[2], pred[3], rows[2], rows[3]);
        rows[0][0] += 1.0;
        rows[1][1] += 1.0;
        rows[2][2] += 1.0;
        rows[3][3] += 1.0;
        for (k = 0; k < 6; k++) {
            if (free_r) {
                rows[0][k] = k == 0 ? 1.0 : 0.0;
            }
            if (free_l) {
                rows[2][k] = k == 2 ? 1.0 : 0.0;
            }
            rows[4][k] = row_c[k];
        }
        /* 0 − τ/r, not −τ/r: without a load the right-hand side stays +0 */
        if (free_r) {
            rows[0][5] -= p->load_Nm[0] / r;
        }
        if (free_l) {
            rows[2][5] -= p->load_Nm[1] / r;
        }
        pp_solve5(rows, force);
        /* each wheel to its friction circle, the caster to its limit: the linearisation may
         * overshoot them within a substep */
        for (i = 0; i < 2; i++) {
            mag = pp_hypot(force[2 * i], force[2 * i + 1]);
            if (mag > limits[i]) {
                force[2 * i] = force[2 * i] * limits[i] / mag;
                force[2 * i + 1] = force[2 * i + 1] * limits[i] / mag;
            }
        }
        if (fabs(force[4]) > limit_c) {
            force[4] = copysign(limit_c, force[4]);
        }
        i = respond(p, h, coef, force, w_new);
        for (k = 0; k < 2; k++) {
            if (k == 0 ? free_r : free_l) { /* its contact point's ground speed after the substep */
                double sum = 0.0;
                int m;
                for (m = 0; m < 5; m++) {
                    sum += hw[2 * k][m] * force[m];
                }
                w_new[k] = (pred[2 * k] + sum) / r;
            }
        }
        if (i) {
            break;
        }
    }
}

/* One implicit step of the wheels, tyres and caster, then one chipmunk step of length h; t_mid
 * the middle of the substep. */
static void substep(pp_plant_t *p, double h, double t_mid)
{
    double big_r = p->half_axle_m, xg = p->xg_m, inv_m = p->inv_m, inv_i = p->inv_i;
    double th = p->body_get_angle(p->body), c = cos(th), s = sin(th);
    pp_vect_t v = p->body_get_velocity(p->body);
    double ux = c * v.x + s * v.y, uy = -s * v.x + c * v.y;
    double om = p->body_get_angular_velocity(p->body);
    double cb = 0.0, sb = 0.0, pcx = 0.0, pcy = 0.0, vcx, vcy;
    double dist, gx, gy, gt, gw0, gw1, gw2, vel[4], pred[4], limits[2], limit_c, hw[4][5], row_c[6];
    double ex4 = 0.0, ey4 = 0.0, z4 = 0.0, force[5], w_new[2], fx_b, fy_b, torque;
    int j, k, caster = p->caster_loaded;

    if (caster) { /* where the caster wheel touches the floor, body axes from P, and how it moves */
        double e = p->caster_trail_m;
        cb = cos(p->beta_rad);
        sb = sin(p->beta_rad);
        pcx = p->caster_pivot_m - e * cb;
        pcy = -e * sb;
    }
    vcx = ux - om * pcy;
    vcy = uy + om * (pcx - xg);

    /* the loads known before the solve: the scenario's τ̄d of (23) (against the axis and against
     * ω), its pushes and the caster's rolling resistance */
    dist = p->dist_amp != 0.0 ? p->dist_amp * sin(p->dist_freq_rad_s * t_mid) : 0.0;
    gx = -dist + p->push_f_N;
    gy = 0.0;
    gt = -dist + p->push_t_Nm;
    if (caster) {
        double roll = -p->caster_rolling * p->load_caster_N * tanh((cb * vcx + sb * vcy) / ROLLING_SMOOTHING_M_S);
        gx = gx + roll * cb;
        gy = gy + roll * sb;
        gt = gt + ((pcx - xg) * roll * sb - pcy * roll * cb);
    }
    gw0 = gx * inv_m;
    gw1 = gy * inv_m;
    gw2 = gt * inv_i;

    /* the chassis' velocity along the wheel contact directions now, and after h under the
     * explicit loads alone */
    vel[0] = ux + om * big_r;
    vel[1] = uy - om * xg;
    vel[2] = ux - om * big_r;
    vel[3] = vel[1];
    pred[0] = vel[0] + h * (gw0 + big_r * gw2);
    pred[1] = vel[1] + h * (gw1 - xg * gw2);
    pred[2] = vel[2] + h * (gw0 - big_r * gw2);
    pred[3] = vel[3] + h * (gw1 - xg * gw2);

    limits[0] = limits[1] = p->limit_wheel_N;
    limit_c = p->limit_caster_N;
    if (p->n_patches) {
        pp_vect_t pos = p->body_get_position(p->body);
        if (p->tyre_slips) {
            limits[0] = mu_under(p, pos.x + s * big_r, pos.y - c * big_r) * p->load_wheel_N;
            limits[1] = mu_under(p, pos.x - s * big_r, pos.y + c * big_r) * p->load_wheel_N;
        }
        if (caster) {
            limit_c = mu_under(p, pos.x + c * pcx - s * pcy, pos.y + s * pcx + c * pcy) * p->load_caster_N;
        }
    }

    for (j = 0; j < 4; j++) {
        for (k = 0; k < 4; k++) {
            hw[j][k] = p->hw[j][k];
        }
        hw[j][4] = 0.0;
    }
    row_c[0] = row_c[1] = row_c[2] = row_c[3] = row_c[5] = 0.0;
    row_c[4] = 1.0; /* without a loaded caster: F = 0 */
    if (caster) {
        /* its sideways contact, direction (−sin β, cos β, z4): F = −c_eff·w, tanh-saturated at the
         * limit and linearised about the sideways speed w now */
        double vel_c, pred_c, wx4, wy4, wz4, col1, row1, own[5], th_z, k_c, b_c;
        ex4 = -sb;
        ey4 = cb;
        z4 = (pcx - xg) * cb + pcy * sb;
        vel_c = -sb * vcx + cb * vcy;
        pred_c = vel_c + h * (ex4 * gw0 + ey4 * gw1 + z4 * gw2);
        wx4 = ex4 * inv_m;
        wy4 = ey4 * inv_m;
        wz4 = z4 * inv_i;
        col1 = h * (wy4 - xg * wz4); /* both lateral directions are (0, 1, −x_g) */
        row1 = h * (ey4 * inv_m + z4 * p->z_over_i[1]);
        own[0] = h * (wx4 + z4 * p->z_over_i[0]);
        own[1] = row1;
        own[2] = h * (wx4 + z4 * p->z_over_i[2]);
        own[3] = row1;
        own[4] = h * (ex4 * wx4 + ey4 * wy4 + z4 * wz4);
        if (limit_c > 0.0) {
            th_z = tanh(-p->caster_c_eff * vel_c / limit_c);
            k_c = p->caster_c_eff * (1.0 - th_z * th_z);
            b_c = limit_c * th_z + k_c * vel_c;
        } else {
            k_c = b_c = 0.0;
        }
        hw[0][4] = h * (wx4 + big_r * wz4);
        hw[1][4] = col1;
        hw[2][4] = h * (wx4 - big_r * wz4);
        hw[3][4] = col1;
        for (k = 0; k < 5; k++) {
            row_c[k] = k_c * own[k];
        }
        row_c[4] = k_c * own[4] + 1.0;
        row_c[5] = b_c - k_c * pred_c;
    }

    solve_contacts(p, h, vel, pred, hw, limits, row_c, limit_c, force, w_new);

    /* the caster wheel swivels (c_s·β' balances the trail's moment of the sideways force) and
     * chipmunk steps the chassis under the contact forces and the explicit loads */
    fx_b = force[0] + force[2] + gx;
    fy_b = force[1] + force[3] + gy;
    torque = gt + (big_r * force[0] - xg * force[1] - big_r * force[2] - xg * force[3]);
    if (caster) {
        fx_b += ex4 * force[4];
        fy_b += ey4 * force[4];
        torque += z4 * force[4];
        p->beta_rad += h * (-p->caster_trail_m * force[4] / p->caster_swivel);
    }
    {
        pp_vect_t world = {c * fx_b - s * fy_b, s * fx_b + c * fy_b};
        p->body_set_force(p->body, world);
    }
    p->body_set_torque(p->body, torque);
    p->space_step(p->space, h);
    advance(p, h, w_new);
}

/* --- steps ---------------------------------------------------------------------------------- */

int pp_integrate(pp_plant_t *p, double start_s, double stop_s)
{
    double span = stop_s - start_s, h;
    uint32_t n, i;
    if (span <= 0.0) {
        return 0;
    }
    n = plant_substeps(span, p->max_substep_s);
    h = span / (double)n;
    if (h != p->h_s) {
        set_substep(p, h);
    }
    for (i = 0; i < n; i++) {
        substep(p, h, start_s + ((double)i + 0.5) * h);
    }
    /* a singular solve or an absurd parameter gives inf or NaN, which spreads to all of these */
    return isfinite(p->w[0] + p->w[1] + p->wm[0] + p->wm[1] + p->beta_rad) ? 0 : PP_DIVERGED;
}

int pp_step(pp_plant_t *p, double dt_s, double u_r_V, double u_l_V)
{
    double t_end;
    if (!p->have_voltages || u_r_V != p->u_r_V || u_l_V != p->u_l_V) { /* held for many steps */
        p->u_r_V = u_r_V;
        p->u_l_V = u_l_V;
        p->drive_Nm[0] = drive_torque(p, u_r_V);
        p->drive_Nm[1] = drive_torque(p, u_l_V);
        p->have_voltages = 1;
    }
    t_end = p->t_s + dt_s;
    if (t_end < p->next_change_s) { /* nothing starts, ends or happens within (t, t_end] */
        int failed = pp_integrate(p, p->t_s, t_end);
        p->t_s = t_end;
        return failed;
    }
    return p->step_in_pieces(dt_s);
}

int pp_machine_step(void *plant, double dt_s, double u_r_V, double u_l_V, double *angles_rad)
{
    pp_plant_t *p = plant;
    int failed = pp_step(p, dt_s, u_r_V, u_l_V);
    angles_rad[0] = p->gear_ratio * p->phi_m[0];
    angles_rad[1] = p->gear_ratio * p->phi_m[1];
    return failed;
}
