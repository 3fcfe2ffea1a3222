
/* x = q π/2 + r with |r| <= π/4; returns q mod 4, or -1 for NaN and ±Inf */
static inline int PREFIXreduce(float x, float *r)
{
  float k;
  uint32_t b;
  memcpy(&b, &x, sizeof b);
  if ((b & 0x7fffffffu) < 0x3f47ae14u) { *r = x; return 0; } /* |x| < 0.78f: k is 0 below, so r = x exactly */
  if ((b & 0x7fffffffu) >= 0x7f800000u) return -1;     /* NaN, ±Inf (a bit test: -ffast-math) */
  k = x * 0.636619772f;                                /* 2/π */
  if (!(k <= 16777216.0f && k >= -16777216.0f)) k = 0.0f; /* |x| beyond 2^24 quadrants: no phase left */
  k = (float)(int32_t)(k + (k >= 0.0f ? 0.5f : -0.5f)); /* (in range before the conversion) */
  *r = fmaf(-k, 1.57079625f, x);                      /* π/2 in three float parts, largest first */
  *r = fmaf(-k, 7.54978942e-08f, *r);
  *r = fmaf(-k, 5.39030253e-15f, *r);
  return (int)((int32_t)k & 3);
}
/* sin r and cos r for |r| <= π/4 */
static inline void PREFIXsincos_r(float r, float *s, float *c)
{
  float r2 = r * r;
  *s = r + r * r2 * (-0.166666672f + r2 * (0.00833333377f + r2 * (-0.000198412701f + r2 * 2.75573143e-06f)));
  *c = 1.0f + r2 * (-0.5f + r2 * (0.0416666679f + r2 * (-0.00138888892f + r2 * (2.48015876e-05f
       - r2 * 2.75573143e-07f))));
}
static inline float PREFIXtrig(float x, int want_cos)
{
  float r, s, c;
  int q = PREFIXreduce(x, &r);
  if (q < 0) return x - x;
  PREFIXsincos_r(r, &s, &c);
  switch ((q + want_cos) & 3) {
    case 0: return s;
    case 1: return c;
    case 2: return -s;
    default: return -c;
  }
}
static inline float PREFIXsinf(float x) { return PREFIXtrig(x, 0); }
static inline float PREFIXcosf(float x) { return PREFIXtrig(x, 1); }
static inline void PREFIXsincosf(float x, float *sn, float *cs) /* both from one reduction: sin = trig(x, 0) */
{
  float r, s, c;
  int q = PREFIXreduce(x, &r);
  if (q < 0) { *sn = *cs = x - x; return; }
  PREFIXsincos_r(r, &s, &c);
  switch (q) {
    case 0: *sn = s; *cs = c; break;
    case 1: *sn = c; *cs = -s; break;
    case 2: *sn = -s; *cs = -c; break;
    default: *sn = -c; *cs = s; break;
  }
}
