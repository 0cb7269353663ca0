/*
 * textscan.c — bounded tokenizer helpers and locale-free number parsing.
 *
 * Decimal to double: W. D. Clinger, "How to read floating point numbers
 * accurately" (PLDI 1990), fast path: when the decimal mantissa m fits in
 * the 53-bit significand and |e| <= 22, both m and 10^|e| are exact doubles
 * and one IEEE multiplication or division gives the correctly rounded
 * m * 10^e. The x87 extension below applies the same argument one precision
 * up and detects the only case where rounding twice could differ. Anything
 * else goes to strtod, which is correct but ~4x slower here (NOTES.md).
 */
#include "io/textscan.h"

#include <float.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

void lam__text_next_line(lam__text *t) {
  const char *nl = memchr(t->p, '\n', (size_t)(t->end - t->p));
  if (nl) {
    t->p = nl + 1;
    t->line++;
  } else {
    t->p = t->end;
  }
}

void lam__text_ws(lam__text *t, int comment) {
  while (t->p < t->end) {
    unsigned char c = (unsigned char)*t->p;
    if (c == '\n') {
      t->line++;
      t->p++;
    } else if (lam__is_blank(c)) {
      t->p++;
    } else if (comment && c == comment) {
      lam__text_next_line(t);
    } else {
      break;
    }
  }
}

size_t lam__text_toklen(const lam__text *t) {
  const char *q = t->p;
  while (q < t->end && !lam__is_space((unsigned char)*q)) q++;
  return (size_t)(q - t->p);
}

int lam__text_rest_numbers(lam__text *t, int comment) {
  for (;;) {
    lam__text_blank(t);
    if (lam__text_eol(t, comment)) break;
    double x;
    const char *q = lam__parse_double(t->p, t->end, &x);
    if (!q || (q < t->end && !lam__is_space((unsigned char)*q) && *q != comment)) return -1;
    t->p = q;
  }
  if (t->p < t->end && *t->p == comment) lam__text_next_line(t);
  return 0;
}

const char *lam__text_tok(const lam__text *t, char buf[32]) {
  if (t->p >= t->end) return "end of file";
  size_t n = lam__text_toklen(t);
  if (n == 0) return *t->p == '\n' ? "end of line" : "a blank";
  if (n > 24) n = 24;
  buf[0] = '\'';
  for (size_t i = 0; i < n; i++) {
    unsigned char c = (unsigned char)t->p[i];
    buf[1 + i] = (char)(c >= 32 && c < 127 ? c : '?');
  }
  buf[1 + n] = '\'';
  buf[2 + n] = 0;
  return buf;
}

int lam__word_eq(const char *p, size_t n, const char *w) {
  for (size_t i = 0; i < n; i++) {
    unsigned char c = (unsigned char)p[i];
    if (c >= 'A' && c <= 'Z') c = (unsigned char)(c - 'A' + 'a');
    if (w[i] == 0 || c != (unsigned char)w[i]) return 0;
  }
  return w[n] == 0;
}

static const double lam__p10[23] = {1e0,  1e1,  1e2,  1e3,  1e4,  1e5,  1e6,  1e7,
                                    1e8,  1e9,  1e10, 1e11, 1e12, 1e13, 1e14, 1e15,
                                    1e16, 1e17, 1e18, 1e19, 1e20, 1e21, 1e22};

#if (defined(__x86_64__) || defined(__i386__)) && LDBL_MANT_DIG == 64
#define LAM_X87 1
/* 10^k is exact in the 64-bit significand for k <= 27 (5^27 < 2^64). */
static const long double lam__p10l[28] = {
    1e0L,  1e1L,  1e2L,  1e3L,  1e4L,  1e5L,  1e6L,  1e7L,  1e8L,  1e9L,
    1e10L, 1e11L, 1e12L, 1e13L, 1e14L, 1e15L, 1e16L, 1e17L, 1e18L, 1e19L,
    1e20L, 1e21L, 1e22L, 1e23L, 1e24L, 1e25L, 1e26L, 1e27L};
#endif

/* Case-insensitive match of a lowercase word at p (bounded). */
static int lam__prefix(const char *p, const char *end, const char *w) {
  size_t n = strlen(w);
  if ((size_t)(end - p) < n) return 0;
  return lam__word_eq(p, n, w);
}

const char *lam__parse_double(const char *p, const char *end, double *out) {
  const char *start = p;
  int neg = 0;
  if (p < end && (*p == '-' || *p == '+')) neg = *p++ == '-';
  if (p < end && (*p == 'n' || *p == 'N' || *p == 'i' || *p == 'I')) {
    if (lam__prefix(p, end, "nan")) {
      *out = neg ? -NAN : NAN;
      return p + 3;
    }
    if (lam__prefix(p, end, "infinity")) {
      *out = neg ? -INFINITY : INFINITY;
      return p + 8;
    }
    if (lam__prefix(p, end, "inf")) {
      *out = neg ? -INFINITY : INFINITY;
      return p + 3;
    }
    return NULL;
  }
  /* Up to 19 significant digits fit in m; later ones only move the
   * exponent (integer part) or are dropped (fraction), and a dropped
   * nonzero digit means m is inexact. */
  uint64_t m = 0;
  int nd = 0, any = 0, inexact = 0;
  int64_t e10 = 0;
  while (p < end && lam__is_digit((unsigned char)*p)) {
    unsigned d = (unsigned)(*p++ - '0');
    any = 1;
    if (nd < 19) {
      m = m * 10 + d;
      if (m) nd++;
    } else {
      e10++;
      inexact |= d != 0;
    }
  }
  if (p < end && *p == '.') {
    p++;
    while (p < end && lam__is_digit((unsigned char)*p)) {
      unsigned d = (unsigned)(*p++ - '0');
      any = 1;
      if (nd < 19) {
        m = m * 10 + d;
        if (m) nd++;
        e10--;
      } else {
        inexact |= d != 0;
      }
    }
  }
  if (!any) return NULL;
  if (p < end && (*p == 'e' || *p == 'E')) {
    const char *q = p + 1;
    int eneg = 0;
    if (q < end && (*q == '-' || *q == '+')) eneg = *q++ == '-';
    if (q < end && lam__is_digit((unsigned char)*q)) {
      int64_t x = 0;
      while (q < end && lam__is_digit((unsigned char)*q)) {
        if (x < 100000) x = x * 10 + (*q - '0'); /* saturate: 1e100000 is inf anyway */
        q++;
      }
      e10 += eneg ? -x : x;
      p = q;
    } /* else: 'e' is not part of the number; the caller sees it */
  }
  if (m == 0) {
    *out = neg ? -0.0 : 0.0;
    return p;
  }
  if (!inexact) {
    if (m <= (UINT64_C(1) << 53) && e10 >= -22 && e10 <= 22) {
      double d = (double)m;
      d = e10 < 0 ? d / lam__p10[-e10] : d * lam__p10[e10];
      *out = neg ? -d : d;
      return p;
    }
#ifdef LAM_X87
    /* m < 2^64 and 10^|e| (|e| <= 27) are exact long doubles, so L is the
     * correctly rounded 64-bit result; rounding L to double is then correct
     * unless L lies exactly halfway between two doubles (low 11 bits of the
     * explicit 64-bit significand = 100 0000 0000b). Results stay within
     * [1e-27, 1e46]: no subnormals, no overflow. */
    if (e10 >= -27 && e10 <= 27) {
      long double L = (long double)m;
      L = e10 < 0 ? L / lam__p10l[-e10] : L * lam__p10l[e10];
      uint64_t sig;
      memcpy(&sig, &L, sizeof sig);
      if ((sig & 0x7FF) != 0x400) {
        double d = (double)L;
        *out = neg ? -d : d;
        return p;
      }
    }
#endif
  }
  /* Slow path: strtod on a bounded, NUL-terminated copy. A number token
   * longer than the copy is not something any mesh writer produces. */
  char buf[512];
  size_t len = (size_t)(p - start);
  if (len >= sizeof buf) return NULL;
  memcpy(buf, start, len);
  buf[len] = 0;
  char *e;
  *out = strtod(buf, &e);
  if ((size_t)(e - buf) != len) return NULL;
  return p;
}
