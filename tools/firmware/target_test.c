/*
 * The generated-C test vectors, run on the host, under the sanitizers and on the emulated
 * Cortex-M4F (float) and Cortex-M7 (double) through semihosting.
 *
 * Every vector is one call of one public function at a random workspace point of the host
 * check (derive/verify.py), with the model's reference computed in mpmath.  A vector passes
 * when the status is the expected one (wherever the point is not within rounding distance of a
 * workspace bound) and, for OK and OUTSIDE_WORKSPACE, the normwise error
 *     err = max_i |out_i - ref_i| / scale_i
 * stays below H_ERROR_GROWTH * u * kappa: the same tolerance, justified in derive/verify.py,
 * as on the host.  Each call is repeated with the outputs aliasing the inputs (allowed by the
 * header), which must give the same bits.  Each function is also called with NaN and -inf
 * inputs, which must give INVALID_INPUT with the outputs untouched.
 *
 * Build: -I build/firmware/<name> -I OUT/c -DVECTORS='"vectors_float.h"' (or double), plus
 * -D<NAME>_USE_FLOAT for float.  Exit status 0 when every vector passes.
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include VECTORS

#define SENTINEL ((h_real)12345)

static double worst[H_N_FNS];
static unsigned failures[H_N_FNS];

static int untouched(const h_real *out, unsigned n)
{
    unsigned i;
    for (i = 0; i < n; ++i) {
        if (out[i] != SENTINEL) {
            return 0;
        }
    }
    return 1;
}

/* The header allows outputs to alias inputs: the same call with the outputs written over the
   inputs of their size must give the same status and the same bits. */
static int aliased_differs(const h_fn *f, const h_real *in, h_status st, const h_real *out)
{
    h_real io[H_MAX_IN];
    h_real rest[H_MAX_OUT];
    unsigned i;
    memcpy(io, in, f->n_in * sizeof io[0]);
    for (i = 0; i < f->n_out; ++i) {
        rest[i] = SENTINEL;
    }
    if (f->call_aliased(io, rest) != st) {
        return 1;
    }
    for (i = 0; i < f->n_out; ++i) {
        const int a = f->alias[i];
        const h_real *got = a >= 0 ? &io[a] : &rest[i];
        if (f->untouched[st] && i < f->n_guarded) {
            if (a >= 0 ? memcmp(got, &in[a], sizeof *got) != 0 : *got != SENTINEL) {
                return 1;
            }
        } else if (memcmp(got, &out[i], sizeof *got) != 0) {
            return 1;
        }
    }
    return 0;
}

static void check_vector(const h_vector *v)
{
    const h_fn *f = &h_fns[v->fn];
    h_real out[H_MAX_OUT];
    unsigned i;
    h_status st;
    for (i = 0; i < f->n_out; ++i) {
        out[i] = SENTINEL;
    }
    st = f->call(v->in, out);
    if ((unsigned)st >= (unsigned)H_N_STATUS) { /* also catches negatives */
        printf("FAIL %s: status %d is not a status\n", f->name, (int)st);
        failures[v->fn]++;
        return;
    }
    if (v->strict && (unsigned)st != v->status) {
        printf("FAIL %s: status %d, expected %u\n", f->name, (int)st, v->status);
        failures[v->fn]++;
    }
    if (f->untouched[st] && !untouched(out, f->n_guarded)) {
        printf("FAIL %s: status %d but outputs written\n", f->name, (int)st);
        failures[v->fn]++;
    }
    if (aliased_differs(f, v->in, st, out)) {
        printf("FAIL %s: the call with outputs aliasing inputs differs\n", f->name);
        failures[v->fn]++;
    }
    if (st != H_OK && st != H_OUTSIDE_WORKSPACE) {
        return;
    }
    for (i = 0; i < f->n_out; ++i) {
        const double got = (double)out[i];
        const double err = fabs(got - v->ref[i]) / v->scale[i] / (H_UNIT_ROUNDOFF * v->kappa);
        if (!(err <= H_ERROR_GROWTH)) { /* also catches NaN */
            printf("FAIL %s: out[%u] = %.17g, reference %.17g, err %.3g u*kappa\n", f->name, i, got, v->ref[i], err);
            failures[v->fn]++;
        }
        if (err > worst[v->fn]) {
            worst[v->fn] = err;
        }
    }
}

/* NaN or inf in any one input scalar: INVALID_INPUT, outputs untouched. */
static void check_non_finite(unsigned fn, const h_real *valid)
{
    const h_fn *f = &h_fns[fn];
    const h_real bad[2] = {(h_real)NAN, (h_real)INFINITY};
    unsigned j, b, i;
    for (j = 0; j < f->n_in; ++j) {
        for (b = 0; b < 2; ++b) {
            h_real in[H_MAX_IN];
            h_real out[H_MAX_OUT];
            h_status st;
            memcpy(in, valid, f->n_in * sizeof in[0]);
            in[j] = b ? -bad[b] : bad[b];
            for (i = 0; i < f->n_out; ++i) {
                out[i] = SENTINEL;
            }
            st = f->call(in, out);
            if (st != H_INVALID_INPUT || !untouched(out, f->n_guarded)) {
                printf("FAIL %s: input %u = %s gave status %d%s\n", f->name, j, b ? "-inf" : "NaN", (int)st,
                       untouched(out, f->n_guarded) ? "" : ", outputs written");
                failures[fn]++;
            }
        }
    }
}

int main(void)
{
    unsigned i, fn, total = 0;
    unsigned seen[H_N_FNS] = {0};
    for (i = 0; i < H_N_VECTORS; ++i) {
        check_vector(&h_vectors[i]);
        if (!seen[h_vectors[i].fn]++) {
            check_non_finite(h_vectors[i].fn, h_vectors[i].in);
        }
    }
    printf("%-24s %8s %12s %s\n", "function", "vectors", "max err", "(u*kappa, " H_PRECISION ")");
    for (fn = 0; fn < H_N_FNS; ++fn) {
        printf("%-24s %8u %12.3f %s\n", h_fns[fn].name, seen[fn], worst[fn], failures[fn] ? "FAIL" : "ok");
        total += failures[fn];
        if (!seen[fn]) {
            printf("FAIL %s: no vectors\n", h_fns[fn].name);
            total++;
        }
    }
    printf("%u vectors, %u failures, limit %.0f u*kappa\n", H_N_VECTORS, total, H_ERROR_GROWTH);
    return total == 0 ? 0 : 1;
}
