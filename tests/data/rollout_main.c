/* Test harness: a compiled closed loop (afotis_rollout) run on inputs read from a file, so a loop cross-compiled
   for another architecture can be run under qemu-user and its numbers compared with CasADi's VM.
   Input (native-endian): longs n, nx, ny, nr, ne, n_const; double tilt_limit; x0[nx]; t[n]; ref[n*nr];
   exo[n*ne]; then per constant: long size, double values[size].
   Output: long status, long bad; x_last[nx]; X_kept[n*nx]; Y_kept[n*ny] (every step kept). */
#include <stdio.h>
#include <stdlib.h>

int afotis_rollout(long n, long k0, const double* x0, const double* t, const double* ref, const double* exo,
                   const double* const* consts, long every, const long* cols, long nc, long ld, double* X_kept,
                   double* Y_kept, double* Y_cols, double* x_last, double tilt_limit, long* bad);

static double* load(FILE* f, long count)
{
    double* v = (double*)malloc(sizeof(double) * (count ? count : 1));
    if (!v || fread(v, sizeof(double), (size_t)count, f) != (size_t)count) { fprintf(stderr, "short input\n"); exit(2); }
    return v;
}

int main(int argc, char** argv)
{
    long h[6], status, bad = -1, i;
    double tilt;
    FILE *in, *out;
    if (argc != 3) { fprintf(stderr, "usage: %s input output\n", argv[0]); return 2; }
    in = fopen(argv[1], "rb");
    if (!in || fread(h, sizeof(long), 6, in) != 6 || fread(&tilt, sizeof(double), 1, in) != 1) return 2;
    {
        long n = h[0], nx = h[1], ny = h[2], nr = h[3], ne = h[4], nk = h[5];
        double *x0 = load(in, nx), *t = load(in, n), *ref = load(in, n * nr), *exo = load(in, n * ne);
        const double** consts = (const double**)malloc(sizeof(double*) * (nk ? nk : 1));
        double *X = (double*)malloc(sizeof(double) * n * nx), *Y = (double*)malloc(sizeof(double) * n * ny);
        double* last = (double*)malloc(sizeof(double) * nx);
        for (i = 0; i < nk; ++i) {
            long size;
            if (fread(&size, sizeof(long), 1, in) != 1) return 2;
            consts[i] = load(in, size);
        }
        fclose(in);
        status = afotis_rollout(n, 0, x0, t, ref, exo, consts, 1, NULL, 0, 0, X, Y, NULL, last, tilt, &bad);
        out = fopen(argv[2], "wb");
        if (!out) return 2;
        fwrite(&status, sizeof(long), 1, out);
        fwrite(&bad, sizeof(long), 1, out);
        fwrite(last, sizeof(double), (size_t)nx, out);
        fwrite(X, sizeof(double), (size_t)(n * nx), out);
        fwrite(Y, sizeof(double), (size_t)(n * ny), out);
        return fclose(out) == 0 ? 0 : 2;
    }
}
