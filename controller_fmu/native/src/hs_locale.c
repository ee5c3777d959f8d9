/*
 * hs_locale.c -- see hs_locale.h.
 */
#if !defined(_WIN32)
#define _GNU_SOURCE 1            /* glibc: strtod_l, newlocale */
#define _DARWIN_C_SOURCE 1
#endif
#include <locale.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#if defined(__APPLE__)
#include <xlocale.h>
#endif

#include "hs_locale.h"

#if defined(_WIN32)

/* mingw's strtod on a copy of the number whose '.' is the locale's decimal point. */
double hs_strtod(const char *s, char **end)
{
    const char *dp = localeconv()->decimal_point;
    char buf[128], *e = NULL;
    size_t i = 0, o = 0, dpl, at = (size_t)-1;
    double v;
    if (!dp || !*dp || (dp[0] == '.' && dp[1] == '\0')) return strtod(s, end);
    dpl = strlen(dp);
    /* the characters a number can hold: sign, digits, letters of inf/nan/hex/exponent, '.'
     * (at most ~120 of them: a longer number ends there, and the caller sees the rest unread) */
    while (s[i] && o + dpl + 1 < sizeof buf) {
        char ch = s[i];
        int keep = (ch >= '0' && ch <= '9') || (ch >= 'a' && ch <= 'z') || (ch >= 'A' && ch <= 'Z')
                   || ch == '+' || ch == '-' || ch == '.' || (i == 0 && (ch == ' ' || ch == '\t'));
        if (!keep || (ch == '.' && at != (size_t)-1)) break;
        if (ch == '.') { at = i; memcpy(buf + o, dp, dpl); o += dpl; }
        else buf[o++] = ch;
        i++;
    }
    buf[o] = '\0';
    v = strtod(buf, &e);
    if (end) {
        size_t used = (size_t)(e - buf);
        /* map the end back: characters after the decimal point moved by dpl - 1 */
        if (at != (size_t)-1 && used > at) used = used >= at + dpl ? used - (dpl - 1) : at;
        *end = (char *)s + used;
    }
    return v;
}

#else

static locale_t c_locale;       /* the "C" locale object, made on first use */

static locale_t the_c_locale(void)
{
    locale_t have = __atomic_load_n(&c_locale, __ATOMIC_ACQUIRE), mine, expected = (locale_t)0;
    if (have) return have;
    mine = newlocale(LC_ALL_MASK, "C", (locale_t)0);
    if (!mine) return (locale_t)0;
    if (__atomic_compare_exchange_n(&c_locale, &expected, mine, 0, __ATOMIC_ACQ_REL, __ATOMIC_ACQUIRE))
        return mine;
    freelocale(mine);           /* another thread was first */
    return expected;
}

__attribute__((destructor)) static void free_c_locale(void)
{
    locale_t l = __atomic_exchange_n(&c_locale, (locale_t)0, __ATOMIC_ACQ_REL);
    if (l) freelocale(l);
}

double hs_strtod(const char *s, char **end)
{
    locale_t l = the_c_locale();
    if (!l) return strtod(s, end);   /* out of memory: the process's locale is all there is */
    return strtod_l(s, end, l);
}

#endif

/* Whatever is not part of a number in C notation is the locale's decimal point: '.'. */
static void normalise_point(char *buf)
{
    char *r = buf, *w = buf;
    while (*r) {
        char ch = *r;
        int number = (ch >= '0' && ch <= '9') || (ch >= 'a' && ch <= 'z') || (ch >= 'A' && ch <= 'Z')
                     || ch == '+' || ch == '-' || ch == ' ';
        if (number) { *w++ = *r++; continue; }
        *w++ = '.';
        while (*r && !((*r >= '0' && *r <= '9') || (*r >= 'a' && *r <= 'z') || (*r >= 'A' && *r <= 'Z')
                       || *r == '+' || *r == '-' || *r == ' '))
            r++;
    }
    *w = '\0';
}

void hs_fmt_number(char *buf, size_t len, const char *fmt, double x)
{
    if (!len) return;
    snprintf(buf, len, fmt, x);
    normalise_point(buf);
}

void hs_fmt_prec(char *buf, size_t len, const char *fmt, int prec, double x)
{
    if (!len) return;
    snprintf(buf, len, fmt, prec, x);
    normalise_point(buf);
}
