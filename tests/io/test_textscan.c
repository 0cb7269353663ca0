/* test_textscan.c — the locale-free number parser against strtod: every
 * result must be the correctly rounded double (bit for bit). */
#include "io_test.h"
#include "io/textscan.h"

#include <float.h>
#include <math.h>

static uint64_t rng = 88172645463325252ull;
static uint64_t next(void) {
  rng ^= rng << 13;
  rng ^= rng >> 7;
  rng ^= rng << 17;
  return rng;
}

/* Parses s with both and compares bits; returns 1 if it parsed. */
static void same_as_strtod(const char *s) {
  size_t n = strlen(s);
  char *exact = malloc(n); /* no terminator: the parser must stay in bounds */
  memcpy(exact, s, n);
  double a = 0;
  const char *e = lam__parse_double(exact, exact + n, &a);
  if (e != exact + n) fail_msg("'%s' not parsed to its end", s);
  char *end;
  double b = strtod(s, &end);
  if (memcmp(&a, &b, sizeof a) && !(isnan(a) && isnan(b)))
    fail_msg("'%s': parsed %.17g (%a), strtod %.17g (%a)", s, a, a, b, b);
  free(exact);
}

static void test_fixed_cases(void **state) {
  const char *cases[] = {
      "0", "-0", "+0", "0.0", "-0.0e5", "1", "-1", "1.5", ".5", "5.", "-.25", "1e0", "1E+2",
      "1e-2", "123456789", "0.1", "0.2", "0.30000000000000004", "3.141592653589793",
      "2.718281828459045235360287", "1e22", "1e23", "9007199254740993",
      "9007199254740992", "18446744073709551615", "18446744073709551616",
      "123456789012345678901234567890", "0.000000000000000000000000000001",
      "4.9406564584124654e-324", "2.2250738585072011e-308", "2.2250738585072014e-308",
      "1.7976931348623157e308", "1.7976931348623159e308", "1e309", "1e-400", "1e100000",
      "-0.52573111211913359", "0.85065080835203988", "8.5065080835203988e-01",
      "5.5511151231257827e-17", "1.0000000000000002", "0.99999999999999989",
      "7.2057594037927933e16", "1.2345678901234567e-27", "1.2345678901234567e27",
      "1.2345678901234567e28", "9.9999999999999999e22", "6.02214076e23",
      "000000000000000000000000000000012.5", "0.0000000000000000000000000000000000125",
      "2.2250738585072012e-308", "nan", "NaN", "-inf", "Infinity", "+INF"};
  for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) same_as_strtod(cases[i]);
}

/* The writers' %.17g output of random doubles, plus shorter forms. */
static void test_random_doubles(void **state) {
  char s[64];
  for (int i = 0; i < 200000; i++) {
    uint64_t u = next();
    double d;
    if (i % 3 == 0) { /* a "typical" coordinate scale */
      d = (double)(u >> 11) / 9007199254740992.0 * 2 - 1;
      d *= pow(10, (int)(next() % 9) - 4);
    } else {
      memcpy(&d, &u, 8);
      if (!isfinite(d)) continue;
    }
    static const char *fmts[] = {"%.17g", "%.16g", "%.15g", "%.9g", "%.6e", "%.3f", "%.20e"};
    snprintf(s, sizeof s, fmts[i % 7], d);
    same_as_strtod(s);
  }
}

/* Random decimal strings, including ties and long mantissas. */
static void test_random_decimals(void **state) {
  char s[128];
  for (int i = 0; i < 100000; i++) {
    int nd = 1 + (int)(next() % 25), p = 0;
    if (next() % 2) s[p++] = '-';
    int dot = (int)(next() % (unsigned)(nd + 1));
    for (int k = 0; k < nd; k++) {
      if (k == dot) s[p++] = '.';
      s[p++] = (char)('0' + next() % 10);
    }
    if (next() % 2) p += snprintf(s + p, sizeof s - (size_t)p, "e%d", (int)(next() % 80) - 40);
    s[p] = 0;
    same_as_strtod(s);
  }
}

static void test_rejects_and_bounds(void **state) {
  const char *bad[] = {"", "-", "+", ".", "e5", "-.e1", "abc", "n", "in", "x1"};
  for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
    double x;
    assert_null(lam__parse_double(bad[i], bad[i] + strlen(bad[i]), &x));
  }
  /* the parser stops where the number stops, and at the bound */
  const char *s = "12.5e3x";
  double x;
  assert_ptr_equal(lam__parse_double(s, s + 7, &x), s + 6);
  assert_true(x == 12500);
  assert_ptr_equal(lam__parse_double(s, s + 3, &x), s + 3);
  assert_true(x == 12);
  assert_ptr_equal(lam__parse_double("1e+", (const char *)"1e+" + 3, &x), (const char *)"1e+" + 1);
  int64_t v;
  const char *big = "99999999999999999999999";
  assert_non_null(lam__parse_int(big, big + strlen(big), &v));
  assert_true(v == INT64_MAX);
  const char *neg = "-42/";
  assert_ptr_equal(lam__parse_int(neg, neg + 4, &v), neg + 3);
  assert_true(v == -42);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_fixed_cases),
      cmocka_unit_test(test_random_doubles),
      cmocka_unit_test(test_random_decimals),
      cmocka_unit_test(test_rejects_and_bounds),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
