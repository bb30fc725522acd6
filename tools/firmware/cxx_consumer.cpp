/*
 * A C++17 user of the generated C.  It includes the generated header (through the call table of
 * tools/firmware/harness.py, which calls every public function) and is linked against the object
 * that the C compiler made of <name>.c: it links only if the header's extern "C" guards give the
 * functions C linkage.  Every test vector is then called from C++: the status must be the
 * expected one (away from a workspace bound) and the outputs of OK and OUTSIDE_WORKSPACE within
 * H_ERROR_GROWTH u kappa of the reference, as in target_test.c.
 *
 * Build: g++ -std=c++17 -I build/firmware/<name> -I OUT/c -DVECTORS='"vectors_double.h"' (or float,
 * with -D<NAME>_USE_FLOAT), linked with <name>.o from gcc and -lm.  Exit status 0 when all pass.
 */
#include <array>
#include <cmath>
#include <cstdio>

#include VECTORS

namespace {

struct Tally {
    unsigned calls = 0;
    unsigned failures = 0;
};

bool within_tolerance(const h_vector &v, const h_fn &f, const std::array<h_real, H_MAX_OUT> &out)
{
    for (unsigned j = 0; j < f.n_out; ++j) {
        const double err = std::fabs(static_cast<double>(out[j]) - v.ref[j]) / v.scale[j] / (H_UNIT_ROUNDOFF * v.kappa);
        if (!(err <= H_ERROR_GROWTH)) { // also catches NaN
            return false;
        }
    }
    return true;
}

} // namespace

int main()
{
    Tally tally;
    for (const h_vector &v : h_vectors) {
        const h_fn &f = h_fns[v.fn];
        std::array<h_real, H_MAX_OUT> out{};
        const h_status st = f.call(v.in, out.data());
        const bool defined = st == H_OK || st == H_OUTSIDE_WORKSPACE;
        const bool status_ok = v.strict == 0 || static_cast<unsigned>(st) == v.status;
        ++tally.calls;
        if (!status_ok || (defined && !within_tolerance(v, f, out))) {
            std::printf("FAIL %s: status %d, expected %u\n", f.name, static_cast<int>(st), static_cast<unsigned>(v.status));
            ++tally.failures;
        }
    }
    std::printf("%u calls of the %u public functions from C++17 (%s), %u failures\n", tally.calls, H_N_FNS,
                H_PRECISION, tally.failures);
    return tally.failures == 0 ? 0 : 1;
}
