/* Branch-free elementary functions of mjhover's compiled aerodynamics (mjhover/physics/_qsaero.c).
 *
 * tanh, atan2, sin/cos and 1/sqrt without branches or libm calls, so that the strip loop
 * vectorises with them; sin_cos falls back to libm only beyond its kernel's range. Included
 * by _qsaero.c alone: everything here is static and compiled as part of it, and what is
 * inlined into the strip loop and into mjh_kernels is multi-versioned with them (see
 * MJH_SIMD_CLONES there). tests/physics/test_native.py holds the kernels against numpy to a few ulp,
 * through mjh_kernels.
 */
#ifndef MJHOVER_QSAERO_KERNELS_H
#define MJHOVER_QSAERO_KERNELS_H

#include <math.h>
#include <stdint.h>
#include <string.h>

/* 1/sqrt(x) for a positive normal x without the divider, whose sqrt and division would
 * otherwise bound the strip loop: an estimate from the exponent bits (relative error below
 * 3.5 %), then four Newton steps, each squaring the error, to within 3 ulp (measured). */
static inline double reciprocal_sqrt(double x) {
  uint64_t bits;
  memcpy(&bits, &x, sizeof(bits));
  bits = 0x5FE6EB50C7B537A9ULL - (bits >> 1);
  double y, half = 0.5 * x;
  memcpy(&y, &bits, sizeof(y));
  for (int i = 0; i < 4; i++) y = y * (1.5 - half * y * y);
  return y;
}

/* m = expm1(-2|x|), |x| capped at 19.1, without branches or library calls so that the strip
 * loop vectorises; tanh|x| = -m / (2 + m), to a few ulp (np.tanh is the reference, and
 * tests/physics/test_native.py holds the two together). Past |x| = 19.1 the double tanh is exactly 1.
 * With y = -2|x| = k ln2 + r, |r| <= ln2 / 2: expm1(y) = 2^k expm1(r) + (2^k - 1). The
 * Cody-Waite split of ln2 is fdlibm's; the shifter 1.5 * 2^52 rounds y / ln2 to the nearest
 * integer k (in [-55, 0]) and leaves it in the low mantissa bits, from which 2^k is built;
 * expm1(r) = r Q(r) with Q the degree-10 interpolant of expm1(r) / r at the Chebyshev nodes
 * of [-ln2/2, ln2/2] (relative error 2.4e-17, found with mpmath). */
static inline double expm1_minus_2abs(double x) {
  const double shifter = 6755399441055744.0, log2e = 1.4426950408889634;
  const double ln2_hi = 6.93147180369123816490e-01, ln2_lo = 1.90821492927058770002e-10;
  double a = fabs(x);
  double y = -2.0 * (a < 19.1 ? a : 19.1);
  double t = y * log2e + shifter;
  double k = t - shifter;
  double r = (y - k * ln2_hi) - k * ln2_lo;
  double q = 2.510520637395701e-08;
  q = q * r + 2.7626357241447223e-07;  q = q * r + 2.7557255425746435e-06;
  q = q * r + 2.4801504346997686e-05;  q = q * r + 0.00019841269874800493;
  q = q * r + 0.0013888888932488599;   q = q * r + 0.008333333333326141;
  q = q * r + 0.04166666666657314;     q = q * r + 0.1666666666666667;
  q = q * r + 0.5000000000000006;      q = q * r + 1.0;
  uint64_t bits;
  memcpy(&bits, &t, sizeof(bits));
  bits = (bits + 1023) << 52;        /* k + 1023 in [968, 1023]: the exponent field of 2^k */
  double scale;
  memcpy(&scale, &bits, sizeof(scale));
  return scale * (r * q) + (scale - 1.0);
}

static inline double tanh_branchless(double x) {
  double m = expm1_minus_2abs(x);
  return copysign(-m / (2.0 + m), x);
}

/* tanh(x1) tanh(x2) and tanh(x3), from m_i = expm1_minus_2abs(x_i), with one division:
 * t_i = -m_i / (2 + m_i), so t1 t2 = m1 m2 (2 + m3) / P and t3 = -m3 (2 + m1)(2 + m2) / P
 * with P = (2 + m1)(2 + m2)(2 + m3), in [1, 8]. */
static inline void sign_switches(double x1, double x2, double x3, double m1, double m2,
                                 double m3, double* t12, double* t3) {
  double p1 = 2.0 + m1, p2 = 2.0 + m2, p3 = 2.0 + m3, p12 = p1 * p2;
  double inv = 1.0 / (p12 * p3);
  *t12 = copysign((m1 * m2) * p3 * inv, x1) * copysign(1.0, x2);
  *t3 = copysign(-m3 * p12 * inv, x3);
}

/* atan2(y, x) for x, y >= 0, in [0, pi/2], without branches or library calls (the strip
 * loop vectorises): atan(t) of t = min / max in [0, 1], by Cephes' atan (S. Moshier): for
 * t > 0.66, atan t = pi/4 + atan((t - 1) / (t + 1)); then u + u^3 P(u^2) / Q(u^2) on
 * |u| <= 0.66 (relative error ~1e-16); pi/2 - atan where y > x. The tail of pi/2 and pi/4
 * that a double misses (Cephes' MOREBITS) is added back. */
static inline double atan2_first_quadrant(double y, double x) {
  const double pio2 = 1.57079632679489661923, pio4 = 7.85398163397448309616e-1;
  const double morebits = 6.123233995736765886130e-17;
  int swap = y > x;
  double hi = swap ? y : x, lo = swap ? x : y;
  double t = lo / (hi > 0 ? hi : 1.0);
  int reduce = t > 0.66;
  double u = reduce ? (t - 1.0) / (t + 1.0) : t;
  double z = u * u;
  double p = (((-8.750608600031904122785e-1 * z - 1.615753718733365076637e1) * z -
               7.500855792314704667340e1) * z - 1.228866684490136173410e2) * z -
             6.485021904942025371773e1;
  double q = ((((z + 2.485846490142306297962e1) * z + 1.650270098316988542046e2) * z +
               4.328810604912902668951e2) * z + 4.853903996359136964868e2) * z +
             1.945506571482613964425e2;
  double at = u * z * p / q + u;
  at = reduce ? pio4 + (at + 0.5 * morebits) : at;
  return swap ? (pio2 - at) + morebits : at;
}

/* sin and cos of a moderate theta (|theta| < 1e8; the strip loop's are within [-0.2, 3.3]),
 * without branches or library calls: theta = n pi/2 + r with |r| <= pi/4 (pi/2 in three
 * parts, as Cephes: the first two have 24 bits, so n times them is exact for |n| < 2^29; the
 * sum misses pi/2 by 8.5e-32, so r is off by at most n 8.5e-32 in absolute terms), Cephes'
 * sin and cos kernels on r (relative error ~1e-16), then swapped and signed by the quadrant
 * n mod 4, read from the shifter's bits as in expm1_minus_2abs. Near a zero of sin or cos
 * beyond the first few quadrants the relative error grows with that absolute one. */
static inline void sincos_moderate(double theta, double* sin_out, double* cos_out) {
  const double two_over_pi = 6.36619772367581343076e-1;
  const double pio2_1 = 1.57079625129699707031, pio2_2 = 7.54978941586159635335e-08,
               pio2_3 = 5.39030285815811905290e-15;
  double t = theta * two_over_pi + 6755399441055744.0;   /* nearest n in the low bits */
  double n = t - 6755399441055744.0;
  double r = ((theta - n * pio2_1) - n * pio2_2) - n * pio2_3;
  double z = r * r;
  double ps = ((((1.58962301576546568060e-10 * z - 2.50507477628578072866e-8) * z +
                 2.75573136213857245213e-6) * z - 1.98412698295895385996e-4) * z +
               8.33333333332211858878e-3) * z - 1.66666666666666307295e-1;
  double pc = ((((-1.13585365213876817300e-11 * z + 2.08757008419747316778e-9) * z -
                 2.75573141792967388112e-7) * z + 2.48015872888517045348e-5) * z -
               1.38888888888730564116e-3) * z + 4.16666666666665929218e-2;
  double sin_r = r + r * z * ps;
  double cos_r = 1.0 - 0.5 * z + z * z * pc;
  uint64_t bits;
  memcpy(&bits, &t, sizeof(bits));
  int quadrant = (int)(bits & 3);   /* n mod 4: 0 (sin r, cos r), 1 (cos r, -sin r), 2, 3: - */
  double s = quadrant & 1 ? cos_r : sin_r, c = quadrant & 1 ? -sin_r : cos_r;
  *sin_out = quadrant & 2 ? -s : s;
  *cos_out = quadrant & 2 ? -c : c;
}

/* sin and cos of any x: the kernel above where its reduction is exact, libm beyond */
static void sin_cos(double x, double* s, double* c) {
  if (fabs(x) < 1e8) {
    sincos_moderate(x, s, c);
  } else {
    *s = sin(x);
    *c = cos(x);
  }
}

#endif  /* MJHOVER_QSAERO_KERNELS_H */
