/*
 * A simulated board for servo_loop.c (the example of docs/firmware.md): the "encoders" follow the paper's
 * case-study trajectory, and after 4 s the simulation checks that the estimated pose reproduces
 * the final leg lengths to the precision's tolerance (ERROR_GROWTH u |q|, derive/verify.py),
 * then ends the program.  Runs on the host, under the sanitizers and under QEMU.
 */
#include <stdio.h>
#include <stdlib.h>

#include "paper_trajectory.h"
#include "tricept.h"

void board_wait_tick(void);
int board_read_legs(tricept_real q[3], tricept_real q_dot[3]);
void board_publish_pose(const tricept_real p[3], const tricept_real v[3], tricept_status status);
void board_fault(const char *why);
void servo_run(const tricept_real p_start[3]);

#ifdef TRICEPT_USE_FLOAT
#define UNIT_ROUNDOFF 5.9604644775390625e-08
#else
#define UNIT_ROUNDOFF 1.1102230246251565e-16
#endif

static long ticks = -1;
static tricept_real last_p[3];
static long published = 0;

void board_fault(const char *why)
{
    printf("servo fault at tick %ld: %s\n", ticks, why);
    exit(2);
}

void board_publish_pose(const tricept_real p[3], const tricept_real v[3], tricept_status status)
{
    unsigned i;
    (void)v;
    (void)status;
    for (i = 0; i < 3; ++i) {
        last_p[i] = p[i];
    }
    ++published;
}

int board_read_legs(tricept_real q[3], tricept_real q_dot[3])
{
    double qd[3], qd_dot[3];
    unsigned i;
    paper_qd((double)ticks * PAPER_DT, qd, qd_dot);
    for (i = 0; i < 3; ++i) {
        q[i] = (tricept_real)qd[i];
        q_dot[i] = (tricept_real)qd_dot[i];
    }
    return 0;
}

void board_wait_tick(void)
{
    const long end = (long)(PAPER_T_END / PAPER_DT + 0.5);
    if (++ticks < end) {
        return;
    }
    {
        const double tol = 128.0 * UNIT_ROUNDOFF * 1500.0; /* mm */
        tricept_real q[3];
        double worst = 0.0;
        unsigned i;
        if (tricept_ik_p(last_p, q) > TRICEPT_OUTSIDE_WORKSPACE) {
            printf("servo: final pose rejected by ik_p\n");
            exit(3);
        }
        for (i = 0; i < 3; ++i) {
            const double d = (double)q[i] - paper_q_end[i];
            worst = d > worst ? d : (-d > worst ? -d : worst);
        }
        printf("servo: %ld ticks, %ld poses published, final p = (%.4f, %.4f, %.4f) mm, "
               "|q(p) - q_d| = %.3g mm (tolerance %.3g)\n",
               ticks, published, (double)last_p[0], (double)last_p[1], (double)last_p[2], worst, tol);
        exit(published == end && worst <= tol ? 0 : 4);
    }
}

int main(void)
{
    tricept_real p0[3];
    unsigned i;
    for (i = 0; i < 3; ++i) {
        p0[i] = (tricept_real)paper_p0[i];
    }
    servo_run(p0);
    return 1; /* servo_run never returns */
}
