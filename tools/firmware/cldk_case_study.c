/*
 * The paper's CLDK case study with the generated kernels, in the precision of the build.
 *
 * For each law (eq. (20) "inverse", eq. (22) "transpose") it integrates p from p0 with Euler
 * steps of 1 ms up to t_end (argument 1, default 4 s; the trajectory stays constant after 2 s)
 * and prints, every 50 ms of the last second and at t_end,
 *   pose <law> <t> <p0> <p1> <p2>
 * (t in s, p in mm, the pose the next step would start from), then
 *   summary <law> <max |e|_inf for t < 2 s> <max |e|_inf for t >= 2 s> <steps flagged OUTSIDE_WORKSPACE>
 * with e as the kernel computed it.  tools/firmware/firmware.py runs the float and double
 * builds and evaluates the true errors of these poses in double.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#include "paper_trajectory.h"
#include "tricept.h"

typedef tricept_status (*cldk_step)(const tricept_real p[3], const tricept_real qd[3],
                                    const tricept_real qd_dot[3], const tricept_real K[9], tricept_real dt,
                                    tricept_real p_next[3], tricept_real v[3], tricept_real e[3]);

static int run(const char *law, cldk_step step, double t_end)
{
    const tricept_real g = (tricept_real)PAPER_GAIN;
    const tricept_real K[9] = {g, 0, 0, 0, g, 0, 0, 0, g};
    const long n = (long)(t_end / PAPER_DT + 0.5);
    tricept_real p[3], v[3], e[3], qd[3], qd_dot[3];
    double max_e[2] = {0.0, 0.0}; /* while q_d moves, and from the jump at 2 s on */
    long k, not_ok = 0;
    unsigned i;
    for (i = 0; i < 3; ++i) {
        p[i] = (tricept_real)paper_p0[i];
    }
    for (k = 0; k < n; ++k) {
        const double t = (double)k * PAPER_DT;
        double qd_d[3], qd_dot_d[3], norm = 0.0;
        tricept_status st;
        paper_qd(t, qd_d, qd_dot_d);
        for (i = 0; i < 3; ++i) {
            qd[i] = (tricept_real)qd_d[i];
            qd_dot[i] = (tricept_real)qd_dot_d[i];
        }
        st = step(p, qd, qd_dot, K, (tricept_real)PAPER_DT, p, v, e); /* p_next aliases p */
        if (st != TRICEPT_OK) {
            ++not_ok;
            if (st != TRICEPT_OUTSIDE_WORKSPACE) {
                printf("%s: status %d at t = %.3f s\n", law, (int)st, t);
                return 1;
            }
        }
        for (i = 0; i < 3; ++i) {
            norm = fabs((double)e[i]) > norm ? fabs((double)e[i]) : norm;
        }
        max_e[t >= 2.0] = norm > max_e[t >= 2.0] ? norm : max_e[t >= 2.0];
        if ((k + 1) % 50 == 0 && k + 1 >= n - 1000) {
            printf("pose %s %.3f %.17g %.17g %.17g\n", law, (double)(k + 1) * PAPER_DT, (double)p[0], (double)p[1],
                   (double)p[2]);
        }
    }
    printf("summary %s %.6g %.6g %ld\n", law, max_e[0], max_e[1], not_ok);
    return 0;
}

int main(int argc, char **argv)
{
    const double t_end = argc > 1 ? atof(argv[1]) : PAPER_T_END;
    int bad = run("inverse", tricept_cldk_step_inverse, t_end);
    bad |= run("transpose", tricept_cldk_step_transpose, t_end);
    return bad;
}
