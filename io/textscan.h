/*
 * textscan.h — bounded tokenizing and number parsing for the text mesh
 * formats (OFF, OBJ, ASCII PLY, ASCII STL). Library-internal.
 *
 * Every function takes an explicit end pointer and never reads at or past
 * it: the buffers handed in are not NUL-terminated (fuzzing reads exact-size
 * buffers under ASan). Numbers are parsed without the locale: we never call
 * setlocale, and a process that did must still read "1.5" as 1.5.
 */
#ifndef LAM_IO_TEXTSCAN_H
#define LAM_IO_TEXTSCAN_H

#include <stddef.h>
#include <stdint.h>

/* Space, tab, CR, VT, FF: blanks within a line. '\n' ends a line. */
static inline int lam__is_blank(unsigned char c) {
  return c == ' ' || c == '\t' || c == '\r' || c == '\v' || c == '\f';
}
static inline int lam__is_space(unsigned char c) { return c == '\n' || lam__is_blank(c); }
static inline int lam__is_digit(unsigned char c) { return (unsigned)(c - '0') < 10u; }

/* A cursor over a text buffer that counts lines (1-based) as it goes. */
typedef struct lam__text {
  const char *p, *end;
  int64_t line;
} lam__text;

/* Skips blanks on the current line. */
static inline void lam__text_blank(lam__text *t) {
  while (t->p < t->end && lam__is_blank((unsigned char)*t->p)) t->p++;
}

/* Skips to just past the next '\n' (or to the end). */
void lam__text_next_line(lam__text *t);

/* Skips blanks, newlines and, when comment != 0, comments from that
 * character to the end of the line. */
void lam__text_ws(lam__text *t, int comment);

/* 1 if the cursor is at the end of a line: end of buffer, '\n', or the
 * comment character (when nonzero). Blanks must have been skipped. */
static inline int lam__text_eol(const lam__text *t, int comment) {
  return t->p >= t->end || *t->p == '\n' || (comment && *t->p == comment);
}

/* The token at the cursor: its length up to the next space (0 at the end
 * or on a space). Does not move the cursor. */
size_t lam__text_toklen(const lam__text *t);

/* Parses a decimal floating-point number at p: [+-] digits [. digits]
 * [(e|E) [+-] digits], or .digits, or nan / inf / infinity (any case).
 * Returns the pointer just past it, or NULL if p does not start a number.
 * The caller checks what follows (a delimiter). The result is correctly
 * rounded: Clinger's fast path (a mantissa of at most 2^53 scaled by an
 * exact power of ten up to 1e22), then the same with the x87 64-bit
 * mantissa where available (17-digit %.17g output lands there), else
 * strtod on a bounded copy of the token. */
const char *lam__parse_double(const char *p, const char *end, double *out);

/* Parses a decimal integer [+-] digits at p. Returns the pointer past it or
 * NULL. Values beyond int64 saturate to INT64_MIN / INT64_MAX (callers
 * range-check everything anyway). */
static inline const char *lam__parse_int(const char *p, const char *end, int64_t *out) {
  int neg = 0;
  if (p < end && (*p == '-' || *p == '+')) neg = *p++ == '-';
  if (p >= end || !lam__is_digit((unsigned char)*p)) return NULL;
  /* 19 digits cannot overflow uint64: no check per digit */
  const char *lim = end - p > 19 ? p + 19 : end;
  uint64_t v = 0;
  while (p < lim && lam__is_digit((unsigned char)*p)) v = v * 10 + (unsigned)(*p++ - '0');
  int big = v > (uint64_t)INT64_MAX;
  while (p < end && lam__is_digit((unsigned char)*p)) big = 1, p++;
  if (big) *out = neg ? INT64_MIN : INT64_MAX;
  else *out = neg ? -(int64_t)v : (int64_t)v;
  return p;
}

/* Skips the rest of the line, which may only hold numbers (extra
 * per-vertex values: w, colours, normals). Returns 0, or -1 with the
 * cursor on the offending token. */
int lam__text_rest_numbers(lam__text *t, int comment);

/* A printable copy of the token at the cursor for messages (at most 24
 * characters, unprintable bytes as '?', "end of file" at the end). */
const char *lam__text_tok(const lam__text *t, char buf[32]);

/* Case-insensitive comparison of the n bytes at p with the lowercase ASCII
 * word w (of length n). */
int lam__word_eq(const char *p, size_t n, const char *w);

#endif
