
#include <stdint.h>
#include <string.h>
#if defined(__GNUC__)
#define PREFIXALWAYS_INLINE static inline __attribute__((always_inline)) /* γ is a constant at each call */
#else
#define PREFIXALWAYS_INLINE static inline
#endif
/* t = y log2 x for x's bits u with exponent e (unbiased), as t = ah + al: ah = y e rounded, al its rounding
   error (one fused multiply-add, a VFMA on an M4F) plus y log2 m, so t = y (e + l) stays exact enough */
PREFIXALWAYS_INLINE float PREFIXpow_log2(uint32_t u, int e, float y, float *ah, float *al)
{
  float m, z, z2, l;
  if ((u & 0x007fffffu) > 0x003504f3u) { u = (u & 0x007fffffu) | 0x3f000000u; e += 1; } /* m > √2: m/2 */
  else u = (u & 0x007fffffu) | 0x3f800000u;
  memcpy(&m, &u, sizeof m);
  z = (m - 1.0f) / (m + 1.0f);
  z2 = z * z;
  l = z * (2.88539124f + z2 * (0.961470783f + z2 * 0.598973930f)); /* minimax: |error| <= 3e-8 for m in [√½, √2) */
  *ah = y * (float)e;
  *al = fmaf(y, (float)e, -*ah) + y * l;
  return *ah + *al;
}
/* 2^t = 2^n p with n the nearest integer to t and p = 2^f, |f| <= 1/2 */
PREFIXALWAYS_INLINE float PREFIXpow_exp2(float t, float ah, float al, int *n)
{
  uint32_t w;
  float r = t + 12582912.0f, f;                              /* adding 3 2^22 rounds t to the nearest integer, */
  memcpy(&w, &r, sizeof w);                                  /* read from the mantissa (so -ffast-math */
  *n = (int)(w & 0x007fffffu) - 0x00400000;                  /* cannot fold (t + c) - c into t) */
  f = (ah - (float)*n) + al;                                 /* |f| <= 1/2; 2^f by a minimax polynomial: */
  return 1.0f + f * (0.693147182f + f * (0.240226477f + f * (0.0555033237f + f * (0.00961843692f   /* 2e-9 */
         + f * (0.00133988750f + f * 0.000153533620f)))));
}
PREFIXALWAYS_INLINE float PREFIXpow_pos(float x, float y) /* x > 0 finite; integer tests where possible */
{
  uint32_t u, w;
  int e, n;
  float t, p, r, ah, al;
  memcpy(&u, &x, sizeof u);
  e = 0;
  if (u < 0x00800000u) { x *= 8388608.0f; memcpy(&u, &x, sizeof u); e = -23; } /* subnormal: scale by 2^23 */
  e += (int)(u >> 23) - 127;
  t = PREFIXpow_log2(u, e, y, &ah, &al);
  memcpy(&w, &t, sizeof w);
  if ((w & 0x7fffffffu) >= 0x43160000u) {                   /* |t| >= 150 or NaN (bit tests: -ffast-math) */
    if ((w & 0x7fffffffu) > 0x7f800000u) return t;
    return (w >> 31) ? 0.0f : 3.40282347e+38f * 2.0f;       /* underflow: 0; overflow: +Inf */
  }
  p = PREFIXpow_exp2(t, ah, al, &n);
  if (n > 127) {                                             /* t just below 128 stays finite */
    if (n > 128) return 3.40282347e+38f * 2.0f;
    n = 127; p *= 2.0f;
  }
  if (n >= -126) { w = (uint32_t)(n + 127) << 23; memcpy(&r, &w, sizeof r); return p * r; }
  w = (uint32_t)(n + 127 + 64) << 23;
  memcpy(&r, &w, sizeof r);
  return p * r * 5.42101086e-20f; /* 2^-64: results in the subnormal range */
}
/* the common case with no range left to test: x in [2^-126, 2^64), |y| <= 1, so |t| <= 126 and 2^t is normal */
PREFIXALWAYS_INLINE float PREFIXpow_core(float x, float y)
{
  uint32_t u, w;
  int n;
  float t, p, r, ah, al;
  memcpy(&u, &x, sizeof u);
  t = PREFIXpow_log2(u, (int)(u >> 23) - 127, y, &ah, &al);
  p = PREFIXpow_exp2(t, ah, al, &n);
  w = (uint32_t)(n + 127) << 23;
  memcpy(&r, &w, sizeof r);
  return p * r;
}
#if defined(__GNUC__)
__attribute__((noinline, cold))
#endif
static float PREFIXpow_rest(float x, float y) /* every other case, out of line: the fast path stays small */
{
  float inf = 3.40282347e+38f * 2.0f;
  uint32_t bits;
  memcpy(&bits, &x, sizeof bits);
  if (bits - 1u < 0x7f7fffffu) return PREFIXpow_pos(x, y);  /* x > 0 and finite: one integer test */
  if (x != x || y != y) return x + y;                       /* NaN */
  if (y == 0.0f) return 1.0f;
  if (x == 0.0f) return y > 0.0f ? 0.0f : inf;
  if (x > 0.0f) return y > 0.0f ? inf : 0.0f;               /* x = +Inf */
  if (!(y >= -16777216.0f && y <= 16777216.0f) || (float)(int32_t)y != y) return (x - x) / (x - x); /* NaN */
  {
    float a = x < -3.40282347e+38f ? (y > 0.0f ? inf : 0.0f) : PREFIXpow_pos(-x, y);
    return ((int32_t)y & 1) ? -a : a;                       /* a negative base, integral y */
  }
}
PREFIXALWAYS_INLINE float PREFIXpowf(float x, float y)
{
  uint32_t bits;
  memcpy(&bits, &x, sizeof bits);
  if (bits - 0x00800000u < 0x5f000000u && y >= -1.0f && y <= 1.0f) /* x in [2^-126, 2^64); y is a constant */
    return PREFIXpow_core(x, y);
  return PREFIXpow_rest(x, y);
}
