/*
 * hs_locale.h -- numbers read and written independently of the host's locale.
 *
 * strtod and printf follow the process's LC_NUMERIC: in a host that called
 * setlocale(LC_ALL, "") on a German or French desktop they read and write a decimal
 * comma, so "0.0" no longer parses and a message would say "1,5".  An FMU's numbers
 * (its description file, its messages) are C-locale text whatever the host chose.
 *
 * hs_strtod is the C library's own conversion run in the C locale, so it gives the
 * same bits strtod gives in a C-locale process:
 *   - glibc and macOS: strtod_l with a "C" locale object (newlocale), made once per
 *     library on first use (a lock-free compare-and-swap; freed when it is unloaded);
 *   - Windows (mingw-w64): the library's strtod is mingw's own (gdtoa), which reads
 *     the decimal point from localeconv(); the '.' of the text is replaced by that
 *     decimal point before it is called.  msvcrt's _strtod_l is a different
 *     conversion, not proved correctly rounded on every Windows, so it is not used.
 * hs_fmt_number prints ONE number with snprintf and turns whatever the locale used as
 * decimal point back into '.', so the digits are printf's own.
 */
#ifndef HS_LOCALE_H
#define HS_LOCALE_H

#include <stddef.h>

/* strtod as in the C locale (same arguments and result). */
double hs_strtod(const char *s, char **end);

/* snprintf(buf, len, fmt, x) for a format holding exactly one double conversion (%g,
 * %.*e needs hs_fmt_prec) and no other text; the decimal point is '.' in any locale. */
void hs_fmt_number(char *buf, size_t len, const char *fmt, double x);

/* The same for "%.*e"-like formats with a precision argument. */
void hs_fmt_prec(char *buf, size_t len, const char *fmt, int prec, double x);

#endif /* HS_LOCALE_H */
