/*
 * libFuzzer target over every public function of the generated C (through the call table of
 * tools/firmware/harness.py, so every kernel of the list is covered).
 *
 * Input: byte 0 picks the function; the following bytes are the raw bit patterns of its input
 * scalars in signature order (missing bytes are zero), so NaN, inf, subnormals, huge and tiny
 * values, dt <= 0 and indefinite K all occur.  The seed corpus is the test vectors.
 *
 * Invariants (abort() on violation, besides ASan and UBSan's own):
 *   - the status is one of the enum's values;
 *   - SINGULAR and INVALID_INPUT leave the outputs untouched, bit for bit (dk_newton: p, also
 *     after NOT_CONVERGED; its iteration count is written on every return);
 *   - OK and OUTSIDE_WORKSPACE give finite outputs;
 *   - the call is deterministic (a second call returns the same status and bits);
 *   - outputs may alias inputs (the header says so): written over the inputs of their size, they
 *     carry the same bits, and untouched statuses leave those inputs as they were.
 */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "harness_calls.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

static void fail(const char *fn, const char *what, const h_real *in, unsigned n_in)
{
    unsigned i;
    fprintf(stderr, "invariant violated by %s: %s\n  inputs:", fn, what);
    for (i = 0; i < n_in; ++i) {
        fprintf(stderr, " %a", (double)in[i]);
    }
    fprintf(stderr, "\n");
    abort();
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    const h_fn *f;
    h_real in[H_MAX_IN], io[H_MAX_IN];
    h_real out[H_MAX_OUT], again[H_MAX_OUT], sentinel[H_MAX_OUT];
    size_t n;
    unsigned i;
    h_status st, st2;
    if (size < 1) {
        return 0;
    }
    f = &h_fns[data[0] % H_N_FNS];
    memset(in, 0, sizeof in);
    n = size - 1 < f->n_in * sizeof in[0] ? size - 1 : f->n_in * sizeof in[0];
    memcpy(in, data + 1, n);
    memset(sentinel, 0xA5, sizeof sentinel);
    memcpy(out, sentinel, sizeof out);
    memcpy(again, sentinel, sizeof again);

    st = f->call(in, out);
    if ((unsigned)st >= (unsigned)H_N_STATUS) { /* also catches negatives */
        fail(f->name, "status outside the enum", in, f->n_in);
    }
    if (f->untouched[st] && memcmp(out, sentinel, f->n_guarded * sizeof out[0]) != 0) {
        fail(f->name, "outputs written although the status says untouched", in, f->n_in);
    }
    if (st == H_OK || st == H_OUTSIDE_WORKSPACE) {
        for (i = 0; i < f->n_out; ++i) {
            if (!isfinite(out[i])) {
                fail(f->name, "non-finite output with status OK or OUTSIDE_WORKSPACE", in, f->n_in);
            }
        }
    }
    st2 = f->call(in, again);
    if (st2 != st || memcmp(out, again, f->n_out * sizeof out[0]) != 0) {
        fail(f->name, "two calls with the same inputs differ", in, f->n_in);
    }
    /* outputs written over the inputs of their size (the header allows aliasing) */
    memcpy(io, in, sizeof io);
    memcpy(again, sentinel, sizeof again);
    if (f->call_aliased(io, again) != st) {
        fail(f->name, "the aliased call returns another status", in, f->n_in);
    }
    for (i = 0; i < f->n_out; ++i) {
        const int a = f->alias[i];
        const h_real *got = a >= 0 ? &io[a] : &again[i];
        const h_real *want = f->untouched[st] && i < f->n_guarded ? (a >= 0 ? &in[a] : &sentinel[i]) : &out[i];
        if (memcmp(got, want, sizeof *got) != 0) {
            fail(f->name, "the call with outputs aliasing inputs gives other bits", in, f->n_in);
        }
    }
    return 0;
}
