
static inline float PREFIXatan01(float z) /* z in [0, 1]; the branches on its bit pattern (integer tests) */
{
  float c, t, u, u2;
  uint32_t b;
  memcpy(&b, &z, sizeof b);
  if (b < 0x3e4bafafu) {                               /* z < tan(π/16): the value of c = t = 0 below, exactly */
    u2 = z * z;
    return z + z * u2 * (-0.333333343f + u2 * (0.200000003f + u2 * (-0.142857149f + u2 * 0.111111112f)));
  }
  if (b < 0x3f2b0dc1u) { c = 0.392699082f; t = 0.414213562f; }          /* z < tan(3π/16): π/8, tan(π/8) */
  else { c = 0.785398163f; t = 1.0f; }                                  /* π/4, tan(π/4) */
  u = (z - t) / (1.0f + z * t);
  u2 = u * u;
  return c + u + u * u2 * (-0.333333343f + u2 * (0.200000003f + u2 * (-0.142857149f + u2 * 0.111111112f)));
}
static inline float PREFIXatan2f(float y, float x)
{
  uint32_t by, bx, ay, ax;
  float fy, fx, a;
  memcpy(&by, &y, sizeof by);
  memcpy(&bx, &x, sizeof bx);
  ay = by & 0x7fffffffu;
  if (bx - 1u < 0x7f7fffffu && ay <= bx) {                              /* 0 < x finite, |y| <= x: the */
    a = PREFIXatan01(fabsf(y) / x);                                     /* common case, as below */
    return (by >> 31) ? -a : a;
  }
  ax = bx & 0x7fffffffu;
  if (ay > 0x7f800000u || ax > 0x7f800000u) return x + y;              /* NaN */
  memcpy(&fy, &ay, sizeof fy);
  memcpy(&fx, &ax, sizeof fx);
  if (ay <= ax) {                                                       /* |y| <= |x| */
    if (ax == 0u) a = 0.0f;                                             /* both zero */
    else if (ax == 0x7f800000u) a = ay == 0x7f800000u ? 0.785398163f : 0.0f;
    else a = PREFIXatan01(fy / fx);
  } else {
    a = ay == 0x7f800000u ? 1.57079637f : 1.57079637f - PREFIXatan01(fx / fy);
  }
  if (bx >> 31) a = 3.14159274f - a;                                    /* x < 0 or x = -0 */
  return (by >> 31) ? -a : a;                                           /* the sign of y, -0 included */
}
static inline float PREFIXasinf(float x)
{
  uint32_t b;
  memcpy(&b, &x, sizeof b);
  if ((b & 0x7fffffffu) > 0x3f800000u) return (x - x) / (x - x);      /* NaN outside [-1, 1] */
  return PREFIXatan2f(x, sqrtf((1.0f - x) * (1.0f + x)));
}
