/* Time per call of a built LinuxCNC kinematics module, called directly (dlopen).
 *
 *     timing MODULE.so RANDOM.bin PATH.bin
 *
 * RANDOM.bin: poses (3 doubles each, mm) spread over the axis box; PATH.bin: consecutive poses of
 * a path, one servo cycle apart.  Prints one JSON object:
 *   inverse_ns      kinematicsInverse at the random poses
 *   forward_warm_ns kinematicsForward along the path, each call seeded with the previous result
 *                   (what LinuxCNC does every servo cycle)
 *   forward_cold_ns kinematicsForward at the random poses from an unusable seed (all zero, as
 *                   before homing): the workspace-centre attempt
 *   forward_fail_ns kinematicsForward on unreachable leg lengths: every attempt runs and fails
 * Each is the least, over REPEATS rounds, of the mean over the set.  The module's HAL pins do
 * not exist here (rtapi_app_main is not called), so the module writes none.
 */
#define _POSIX_C_SOURCE 200809L
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

typedef struct {
    double x, y, z, a, b, c, u, v, w; /* EmcPose: tran, then a, b, c, u, v, w */
} pose_t;

typedef int (*fwd_fn)(const double *, pose_t *, const unsigned long *, unsigned long *);
typedef int (*inv_fn)(const pose_t *, double *, const unsigned long *, unsigned long *);

#define REPEATS 7

static double now(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

static double *load(const char *path, size_t *n)
{
    FILE *f = fopen(path, "rb");
    double *data;
    long size;
    if (f == NULL || fseek(f, 0, SEEK_END) != 0 || (size = ftell(f)) <= 0 || fseek(f, 0, SEEK_SET) != 0) {
        fprintf(stderr, "cannot read %s\n", path);
        exit(2);
    }
    data = malloc((size_t)size);
    if (data == NULL || fread(data, 1, (size_t)size, f) != (size_t)size) {
        fprintf(stderr, "cannot read %s\n", path);
        exit(2);
    }
    fclose(f);
    *n = (size_t)size / (3 * sizeof(double));
    return data;
}

static pose_t at(const double *p)
{
    pose_t w = {p[0], p[1], p[2], 0, 0, 0, 0, 0, 0};
    return w;
}

int main(int argc, char **argv)
{
    void *so;
    fwd_fn fwd;
    inv_fn inv;
    size_t nr, np, i;
    double *rnd, *path, *qr, *qp, best[4] = {1e30, 1e30, 1e30, 1e30}, sink = 0.0;
    unsigned long ff = 0, fi = 0;
    int r, k, bad = 0;
    const double unreachable[3] = {1.0, 1.0, 1.0};

    if (argc != 4) {
        fprintf(stderr, "usage: %s MODULE.so RANDOM.bin PATH.bin\n", argv[0]);
        return 2;
    }
    so = dlopen(argv[1], RTLD_LAZY | RTLD_LOCAL);
    if (so == NULL) {
        fprintf(stderr, "%s\n", dlerror());
        return 2;
    }
    *(void **)&fwd = dlsym(so, "kinematicsForward");
    *(void **)&inv = dlsym(so, "kinematicsInverse");
    if (fwd == NULL || inv == NULL) {
        fprintf(stderr, "no kinematicsForward/kinematicsInverse in %s\n", argv[1]);
        return 2;
    }
    rnd = load(argv[2], &nr);
    path = load(argv[3], &np);
    qr = malloc(3 * sizeof(double) * nr);
    qp = malloc(3 * sizeof(double) * np);
    if (qr == NULL || qp == NULL) {
        return 2;
    }
    for (i = 0; i < nr; ++i) {
        pose_t w = at(rnd + 3 * i);
        bad |= inv(&w, qr + 3 * i, &fi, &ff) != 0;
    }
    for (i = 0; i < np; ++i) {
        pose_t w = at(path + 3 * i);
        bad |= inv(&w, qp + 3 * i, &fi, &ff) != 0;
    }
    for (k = 0; k < REPEATS; ++k) {
        double t0, t;
        double q[3];
        pose_t w;

        t0 = now();
        for (i = 0; i < nr; ++i) {
            w = at(rnd + 3 * i);
            r = inv(&w, q, &fi, &ff);
            bad |= r != 0;
            sink += q[0];
        }
        t = (now() - t0) / (double)nr;
        best[0] = t < best[0] ? t : best[0];

        w = at(path); /* seeded with the first pose, then each call with the previous result */
        t0 = now();
        for (i = 0; i < np; ++i) {
            r = fwd(qp + 3 * i, &w, &ff, &fi);
            bad |= r != 0;
        }
        t = (now() - t0) / (double)np;
        best[1] = t < best[1] ? t : best[1];
        sink += w.x;

        t0 = now();
        for (i = 0; i < nr; ++i) {
            w = at(rnd); /* overwritten below */
            w.x = w.y = w.z = 0.0;
            r = fwd(qr + 3 * i, &w, &ff, &fi);
            bad |= r != 0;
            sink += w.z;
        }
        t = (now() - t0) / (double)nr;
        best[2] = t < best[2] ? t : best[2];

        t0 = now();
        for (i = 0; i < 100; ++i) {
            w = at(rnd);
            r = fwd(unreachable, &w, &ff, &fi);
            bad |= r != -1;
        }
        t = (now() - t0) / 100.0;
        best[3] = t < best[3] ? t : best[3];
    }
    printf("{\"inverse_ns\": %.1f, \"forward_warm_ns\": %.1f, \"forward_cold_ns\": %.1f, \"forward_fail_ns\": %.1f, "
           "\"n_random\": %zu, \"n_path\": %zu, \"repeats\": %d, \"ok\": %s, \"sink\": %.3f}\n",
           1e9 * best[0], 1e9 * best[1], 1e9 * best[2], 1e9 * best[3], nr, np, REPEATS, bad ? "false" : "true",
           sink != sink ? 0.0 : 1.0);
    free(qr);
    free(qp);
    free(rnd);
    free(path);
    return bad ? 1 : 0;
}
