/* The analytic plant's integration: AnalyticPlant.step and plant_analytic.rk4 for one robot. */
#include <math.h>

#include "analytic.h"
#include "substeps.h"

int ap_abi_version(void)
{
    return AP_ABI_VERSION;
}

/* Timeline.piece_end: the next payload event or push edge after t_s, or t_end_s. */
static double piece_end(const ap_plant_t *p, double t_s, double t_end_s)
{
    double stop = t_end_s;
    uint32_t i;
    if (p->next_payload < p->n_payload && p->payload_t_s[p->next_payload] < stop) {
        stop = p->payload_t_s[p->next_payload];
    }
    for (i = 0; i < p->n_edges; i++) {
        if (t_s < p->edges_t_s[i] && p->edges_t_s[i] < stop) {
            return p->edges_t_s[i];
        }
    }
    return stop;
}

void ap_take_due_payload(ap_plant_t *p)
{
    double added = 0.0;
    while (p->next_payload < p->n_payload && p->payload_t_s[p->next_payload] <= p->t_s) {
        added += p->payload_kg[p->next_payload];
        p->next_payload++;
    }
    p->mass_kg += added;
}

/* model.scenario.push_totals */
static void push_totals(const ap_plant_t *p, double t_s, double *force_N, double *torque_Nm)
{
    uint32_t i;
    *force_N = 0.0;
    *torque_Nm = 0.0;
    for (i = 0; i < p->n_pushes; i++) {
        if (p->push_t_s[i] <= t_s && t_s < p->push_t_s[i] + p->push_duration_s[i]) {
            *force_N += p->push_force_N[i];
            *torque_Nm += p->push_torque_Nm[i];
        }
    }
}

/* n RK4 substeps of length h from p->t_s, with v' = av − kv v − dv sin(wf t) and its ω twin. */
static void rk4(ap_plant_t *p, double h, uint32_t n, const double k[6])
{
    const double av = k[0], aw = k[1], kv = k[2], kw = k[3], dv = k[4], dw = k[5];
    const double d = p->com_offset_m, wf = p->dist_freq_rad_s, t0 = p->t_s;
    const double hh = 0.5 * h, h6 = h / 6.0;
    const int disturbed = dv != 0.0 || dw != 0.0;
    double x = p->x_m, y = p->y_m, th = p->th_rad, s = p->s_m, v = p->v_m_s, w = p->w_rad_s;
    double s0 = 0.0, s1 = 0.0, s2 = 0.0;
    uint32_t i;

    if (disturbed) {
        s2 = sin(wf * t0);
    }
    for (i = 0; i < n; i++) {
        double t = t0 + (double)i * h;
        double c, sn, x1, y1, v1, w1, vb, wb, x2, y2, v2, w2, vc, wc, x3, y3, v3, w3, vd, wd, x4, y4, v4, w4;
        if (disturbed) { /* a substep starts where the previous one ended */
            s0 = s2;
            s1 = sin(wf * (t + hh));
            s2 = sin(wf * (t + h));
        }
        c = cos(th);
        sn = sin(th);
        x1 = v * c - d * w * sn;
        y1 = v * sn + d * w * c;
        v1 = av - kv * v - dv * s0;
        w1 = aw - kw * w - dw * s0;

        vb = v + hh * v1;
        wb = w + hh * w1;
        c = cos(th + hh * w);
        sn = sin(th + hh * w);
        x2 = vb * c - d * wb * sn;
        y2 = vb * sn + d * wb * c;
        v2 = av - kv * vb - dv * s1;
        w2 = aw - kw * wb - dw * s1;

        vc = v + hh * v2;
        wc = w + hh * w2;
        c = cos(th + hh * wb);
        sn = sin(th + hh * wb);
        x3 = vc * c - d * wc * sn;
        y3 = vc * sn + d * wc * c;
        v3 = av - kv * vc - dv * s1;
        w3 = aw - kw * wc - dw * s1;

        vd = v + h * v3;
        wd = w + h * w3;
        c = cos(th + h * wc);
        sn = sin(th + h * wc);
        x4 = vd * c - d * wd * sn;
        y4 = vd * sn + d * wd * c;
        v4 = av - kv * vd - dv * s2;
        w4 = aw - kw * wd - dw * s2;

        x += h6 * (x1 + 2.0 * (x2 + x3) + x4);
        y += h6 * (y1 + 2.0 * (y2 + y3) + y4);
        th += h6 * (w + 2.0 * (wb + wc) + wd);
        s += h6 * (v + 2.0 * (vb + vc) + vd);
        v += h6 * (v1 + 2.0 * (v2 + v3) + v4);
        w += h6 * (w1 + 2.0 * (w2 + w3) + w4);
    }
    p->x_m = x;
    p->y_m = y;
    p->th_rad = th;
    p->s_m = s;
    p->v_m_s = v;
    p->w_rad_s = w;
}

/* One piece: voltages, mass and pushes constant. */
static void integrate(ap_plant_t *p, double h, uint32_t n, double u_r, double u_l, double push_N, double push_Nm)
{
    const double m = p->mass_kg;
    const double j = p->inertia_kgm2 - m * p->com_offset_sq_m2;
    double k[6];
    k[0] = (p->force_per_V * (u_r + u_l) + push_N) / m;
    k[1] = (p->torque_per_V * (u_r - u_l) + push_Nm) / j;
    k[2] = p->damp_v / m;
    k[3] = p->damp_w / j;
    k[4] = p->dist_amp / m;
    k[5] = p->dist_amp / j;
    rk4(p, h, n, k);
}

void ap_step(ap_plant_t *p, double dt_s, double u_r_V, double u_l_V)
{
    const double t_end = p->t_s + dt_s;
    for (;;) {
        const double stop = piece_end(p, p->t_s, t_end);
        const double span = stop - p->t_s;
        if (span > 0.0) {
            const uint32_t n = plant_substeps(span, p->max_substep_s);
            double push_N = 0.0, push_Nm = 0.0;
            if (p->n_pushes != 0u) {
                push_totals(p, p->t_s + 0.5 * span, &push_N, &push_Nm);
            }
            integrate(p, span / (double)n, n, u_r_V, u_l_V, push_N, push_Nm);
        }
        p->t_s = stop;
        ap_take_due_payload(p);
        if (stop >= t_end) {
            return;
        }
    }
}

void ap_motor_angles(const ap_plant_t *p, double *angles_rad)
{
    const double turn = p->half_axle_m * (p->th_rad - p->th0_rad);
    angles_rad[0] = p->gear_ratio * ((p->s_m + turn) / p->wheel_radius_m);
    angles_rad[1] = p->gear_ratio * ((p->s_m - turn) / p->wheel_radius_m);
}

int ap_machine_step(void *plant, double dt_s, double u_r_V, double u_l_V, double *angles_rad)
{
    ap_step(plant, dt_s, u_r_V, u_l_V);
    ap_motor_angles(plant, angles_rad);
    return 0;
}
