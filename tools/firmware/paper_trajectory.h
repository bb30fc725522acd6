/*
 * The case study of the paper (Section 4): desired leg lengths q_d(t) (mm), their rates (mm/s),
 * the initial pose and the gain.  Computed in double whatever the kernels' precision, so that
 * a float build measures the kernels' rounding, not the trajectory's.
 */
#ifndef PAPER_TRAJECTORY_H
#define PAPER_TRAJECTORY_H

#define PAPER_DT 1e-3      /* Euler step (s) */
#define PAPER_T_END 4.0    /* s */
#define PAPER_GAIN 500.0   /* K = 500 I (1/s) */

static const double paper_p0[3] = {0.0, 0.0, 1479.6}; /* mm, "corresponding to q = [1500 1500 1500]" */

/* q_d = c3 t^3 + c2 t^2 + 1500 for 0 <= t <= 2 s, then constant [891, 838, 1337], as printed.
   Note: the cubics reach [892, 840, 1336] at t = 2 s, so the printed q_d jumps by [-1, -2, +1] mm
   there; we keep the printed values, and the jump shows as a transient right after 2 s. */
static const double paper_c3[3] = {152.0, 165.0, 41.0};
static const double paper_c2[3] = {-456.0, -495.0, -123.0};
static const double paper_q_end[3] = {891.0, 838.0, 1337.0};

static void paper_qd(double t, double qd[3], double qd_dot[3])
{
    unsigned i;
    for (i = 0; i < 3; ++i) {
        if (t <= 2.0) {
            qd[i] = (paper_c3[i] * t + paper_c2[i]) * t * t + 1500.0;
            qd_dot[i] = (3.0 * paper_c3[i] * t + 2.0 * paper_c2[i]) * t;
        } else {
            qd[i] = paper_q_end[i];
            qd_dot[i] = 0.0;
        }
    }
}

#endif
