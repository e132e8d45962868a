/* The rigid-body plant's substep (sim_mcu/plants/pymunk/): tyres, caster and drive trains solved
 * implicitly, then one step of the pymunk space, whose chipmunk functions it calls directly.
 *
 * pymunk/plant.py builds the space, computes and checks every constant, handles the
 * scenario's events (payload, pushes, wheel loads, patches and obstacles come and go only
 * between pieces of a step) and keeps its state here; a step that meets no event runs in C
 * from start to end. The equations are in pymunk.c. Each expression is evaluated in a fixed
 * order, with no fused multiply-adds and math.hypot's algorithm, so the trajectories are pinned
 * floats (tests/test_plant_pymunk_pinned.py). */
#ifndef PLANT_PYMUNK_H
#define PLANT_PYMUNK_H

#include <stdint.h>

#define PP_ABI_VERSION 3
/* What pp_step and pp_integrate return: 0, PP_FAILED (step_in_pieces raised) or PP_DIVERGED. */
#define PP_FAILED 1
#define PP_DIVERGED 2
/* Doubles per active floor patch in pp_plant_t.patches: min x, min y, max x, max y, mu. */
#define PP_PATCH_DOUBLES 5

typedef struct {
    double x, y;
} pp_vect_t; /* chipmunk's cpVect */

typedef struct {
    /* chipmunk, through pymunk: the chassis body, its space, and the functions the substep calls */
    void *space, *body;
    double (*body_get_angle)(const void *body);
    double (*body_get_angular_velocity)(const void *body);
    pp_vect_t (*body_get_velocity)(const void *body);
    pp_vect_t (*body_get_position)(const void *body);
    void (*body_set_force)(void *body, pp_vect_t force_N);
    void (*body_set_torque)(void *body, double torque_Nm);
    void (*space_step)(void *space, double dt_s);
    /* Python's step for a dt that meets an event (PymunkPlant._step_in_pieces): 0 or PP_FAILED */
    int (*step_in_pieces)(double dt_s);

    /* constants */
    double wheel_radius_m, half_axle_m, gear_ratio;
    double c_long, c_lat; /* tyre stiffness, N per m/s (rigid_N_s_per_m without [tyre]) */
    double caster_pivot_m, caster_trail_m, caster_swivel, caster_c_eff, caster_rolling;
    double rotor_at_wheel_kgm2, wheel_kgm2, coulomb_Nm, half_gap_rad;
    double damping;                      /* back-EMF's and viscous friction's, N·m·s/rad */
    double torque_gain, limit_V, dead_V; /* drive_torque's */
    double dist_amp, dist_freq_rad_s, max_substep_s;
    /* the mass properties, payload included */
    double xg_m, inv_m, inv_i, load_caster_N, load_wheel_N;
    /* what holds until next_change_s: pushes, friction limits off the patches (inf: none), and
     * the wheel loads (right, left; + against forward rotation) */
    double push_f_N, push_t_Nm, limit_wheel_N, limit_caster_N, floor_mu, next_change_s;
    double load_Nm[2];
    const double *patches; /* the floor patches there, PP_PATCH_DOUBLES each, later ones on top */

    /* state */
    double t_s, beta_rad;
    double w[2], wm[2], th_w[2], phi_m[2]; /* wheel, motor/N speeds; wheel, motor/N angles */
    double u_r_V, u_l_V, drive_Nm[2];      /* the voltages held and their drive torques */
    /* the substep length's constants (h_s 0: none yet) */
    double h_s, hw[4][4], z_over_i[3], k_engaged, k_wheel, k_motor;

    int32_t tyre_slips, caster_loaded, n_patches, have_voltages;
    int32_t engaged[2], massless[2], side[2], sigma[2];
} pp_plant_t;

int pp_abi_version(void);
uint32_t pp_struct_size(void);
/* Advance by dt_s with the voltages held: in C up to the next change, else by step_in_pieces. */
int pp_step(pp_plant_t *p, double dt_s, double u_r_V, double u_l_V);
/* Integrate one piece of a step, from start_s to stop_s, in equal substeps (no event inside). */
int pp_integrate(pp_plant_t *p, double start_s, double stop_s);
/* pp_step, then the motor-shaft angles: the emulator's plant call (emu_plant_fn). */
int pp_machine_step(void *plant, double dt_s, double u_r_V, double u_l_V, double *angles_rad);
/* CPython's math.hypot of two numbers, to the bit (exported for its test). */
double pp_hypot(double x, double y);
/* x with a·x = b for five unknowns, rows [a_i0..a_i4, b_i], reordered (exported for its test). */
void pp_solve5(double rows[5][6], double x[5]);

#endif
