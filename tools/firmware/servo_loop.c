/*
 * servo_loop.c: a 1 kHz servo loop that estimates the Tricept's platform position from its leg
 * encoders with one CLDK step per tick (paper eq. (20)), and acts on every status.
 *
 * The board supplies the four functions declared below.  The estimate is the only state: it
 * lives in servo_run's frame, the kernels keep none (so several axes groups or tasks may call
 * them concurrently).  Build with the generated tricept.c; add -DTRICEPT_USE_FLOAT on an FPU
 * without double (Cortex-M4F).
 */
#include "tricept.h"

/* --- provided by the board --------------------------------------------------------------- */
void board_wait_tick(void);                                   /* returns once per 1 ms */
int board_read_legs(tricept_real q[3], tricept_real q_dot[3]); /* mm, mm/s; 0 when valid */
void board_publish_pose(const tricept_real p[3], const tricept_real v[3], tricept_status status);
void board_fault(const char *why);                            /* safe stop; does not return */

#define SERVO_DT TRICEPT_R(0.001)     /* s: the 1 kHz tick */
#define SERVO_GAIN TRICEPT_R(500.0)   /* 1/s: K = 500 I as in the paper; K dt < 1 keeps Euler stable */
#define SERVO_MAX_E TRICEPT_R(5.0)    /* mm: larger leg errors mean the estimate lost track */

void servo_run(const tricept_real p_start[3]);

void servo_run(const tricept_real p_start[3])
{
    static const tricept_real K[9] = {SERVO_GAIN, 0, 0, 0, SERVO_GAIN, 0, 0, 0, SERVO_GAIN};
    tricept_real p[3], v[3], e[3], q[3], q_dot[3];
    unsigned i;
    for (i = 0; i < 3; ++i) {
        p[i] = p_start[i]; /* a pose known to match the legs at start-up, e.g. the homing pose */
        e[i] = 0;
    }
    for (;;) {
        tricept_status st;
        board_wait_tick();
        if (board_read_legs(q, q_dot) != 0) {
            board_fault("encoder read failed");
        }
        /* The encoders' q is the CLDK's q_d; p is updated in place (outputs may alias inputs). */
        st = tricept_cldk_step_inverse(p, q, q_dot, K, SERVO_DT, p, v, e);
        if (st == TRICEPT_SINGULAR) {
            /* J^-1 nearly singular: the transpose law needs no inverse and still converges */
            st = tricept_cldk_step_transpose(p, q, q_dot, K, SERVO_DT, p, v, e);
        }
        switch (st) {
        case TRICEPT_OK:
            board_publish_pose(p, v, st);
            break;
        case TRICEPT_OUTSIDE_WORKSPACE:
            /* p and v are valid but beyond the geometry's workspace: publish them and let the
               motion controller stop or retract; they are not an error of the estimate */
            board_publish_pose(p, v, st);
            break;
        case TRICEPT_SINGULAR:
        case TRICEPT_INVALID_INPUT:
            /* outputs untouched: p still holds the last good estimate.  A NaN or an absurd
               encoder value, or a pose the parametrisation excludes: the estimate cannot be
               trusted any more */
            board_fault(st == TRICEPT_SINGULAR ? "singular configuration" : "invalid leg data");
            break;
        case TRICEPT_NOT_CONVERGED:
        default:
            board_fault("unexpected status"); /* a CLDK step never returns NOT_CONVERGED */
            break;
        }
        for (i = 0; i < 3; ++i) {
            if (e[i] > SERVO_MAX_E || e[i] < -SERVO_MAX_E) {
                board_fault("CLDK lost track of the legs");
            }
        }
    }
}
