/*
 * hs_fmu_desc.c -- strict parser of resources/hyperstable_native.txt and the
 * resource-location URI (see hs_fmu_desc.h for the format).
 *
 * Strict means: every line is one of the records of the format, in order, every
 * number parses completely and is finite, value references run 0 .. M-1, the
 * counts agree, and nothing follows "end".  Anything else refuses the file with a
 * message naming the line, so a damaged or foreign file never half-configures an
 * instance.
 */
#include "hs_fmu_desc.h"
#include "hs_controller.h"   /* HS_MAX_CHANNELS: the FMI layer's per-channel arrays */
#include "hs_locale.h"       /* hs_strtod: numbers in C notation whatever the host's locale */

#include <ctype.h>
#include <errno.h>
#include <limits.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef struct {
    const char *p, *end;
    long line;
    char buf[4096];          /* the current line (longer lines are refused) */
    char *tok;               /* strtok-like cursor inside buf */
} reader;

static void fail(char *msg, size_t len, long line, const char *fmt, ...) {
    char tmp[512];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(tmp, sizeof tmp, fmt, ap);
    va_end(ap);
    if (msg && len) snprintf(msg, len, "hyperstable_native.txt, line %ld: %s", line, tmp);
}

/* Next line into r->buf; 0 at the end of the text, -1 if too long or unterminated. */
static int next_line(reader *r) {
    const char *nl;
    size_t n;
    if (r->p >= r->end) return 0;
    nl = memchr(r->p, '\n', (size_t)(r->end - r->p));
    r->line++;
    if (!nl) return -1;
    n = (size_t)(nl - r->p);
    if (n >= sizeof r->buf) return -1;
    memcpy(r->buf, r->p, n);
    r->buf[n] = '\0';
    if (memchr(r->buf, '\0', n)) return -1;
    r->p = nl + 1;
    r->tok = r->buf;
    return 1;
}

/* Next space-separated token of the line (NULL at its end); two spaces in a row,
 * leading or trailing spaces make an empty token, which the callers refuse. */
static char *token(reader *r) {
    char *s = r->tok, *sp;
    if (!s) return NULL;
    sp = strchr(s, ' ');
    if (sp) { *sp = '\0'; r->tok = sp + 1; }
    else r->tok = NULL;
    return s;
}

static int parse_ll(const char *s, long long lo, long long hi, long long *out) {
    char *e;
    long long v;
    if (!s || !*s || isspace((unsigned char)*s)) return 1;
    errno = 0;
    v = strtoll(s, &e, 10);
    if (errno || *e || v < lo || v > hi) return 1;
    *out = v;
    return 0;
}

/* A number (inf and -inf allowed: unbounded parameters such as pole_max; NaN never). */
static int parse_real(const char *s, double *out) {
    char *e;
    double v;
    if (!s || !*s || isspace((unsigned char)*s)) return 1;
    v = hs_strtod(s, &e);
    if (*e || isnan(v)) return 1;
    *out = v;
    return 0;
}

/* "word VALUE" with exactly one value token. */
static const char *keyed(reader *r, const char *word) {
    char *k, *v;
    if (next_line(r) != 1) return NULL;
    k = token(r);
    if (!k || strcmp(k, word) != 0) return NULL;
    v = token(r);
    if (!v || r->tok) return NULL;
    return v;
}

static int lookup(const char *s, const char *const *names, int count) {
    int i;
    for (i = 0; i < count; i++)
        if (strcmp(s, names[i]) == 0) return i + 1;
    return 0;
}

static const char *const KINDS[] = {"controller", "plant", "pi", "reference", "passthrough"};
static const char *const TYPES[] = {"Real", "Integer", "Boolean"};
static const char *const CAUS[] = {"input", "output", "parameter"};
static const char *const VARI[] = {"continuous", "discrete", "fixed", "tunable"};

static int valid_guid(const char *g) {
    size_t n = strlen(g), i;
    if (n < 3 || n >= 64 || g[0] != '{' || g[n - 1] != '}') return 0;
    for (i = 1; i + 1 < n; i++)
        if (!(isxdigit((unsigned char)g[i]) || g[i] == '-')) return 0;
    return 1;
}

static int parse_name(const char *s, hs_desc_var *v) {
    size_t n = strlen(s), k;
    const char *br;
    if (n == 0 || n >= HS_DESC_MAX_NAME) return 1;
    for (k = 0; k < n; k++) {
        unsigned char c = (unsigned char)s[k];
        if (!(isalnum(c) || c == '_' || c == '[' || c == ']')) return 1;
    }
    memcpy(v->name, s, n + 1);
    br = strchr(s, '[');
    if (!br) {
        if (strchr(s, ']')) return 1;
        memcpy(v->key, s, n + 1);
        v->channel = -1;
        return 0;
    }
    {
        char digits[16];
        size_t m = (size_t)(s + n - 1 - (br + 1));
        long long idx;
        if (br == s || s[n - 1] != ']' || m == 0 || m >= sizeof digits) return 1;
        memcpy(digits, br + 1, m);
        digits[m] = '\0';
        if (digits[0] == '0' || parse_ll(digits, 1, 1000000, &idx)) return 1;
        memcpy(v->key, s, (size_t)(br - s));
        v->key[br - s] = '\0';
        v->channel = (int)idx - 1;
    }
    return 0;
}

void hs_desc_free(hs_desc *d, hs_free_fn release) {
    if (!d) return;
    if (d->vars) release(d->vars);
    if (d->table) release(d->table);
    if (d->source) release(d->source);
    d->vars = NULL; d->table = NULL; d->source = NULL;
}

int hs_desc_parse(hs_desc *d, const char *text, size_t len, hs_alloc_fn alloc, hs_free_fn release,
                  char *msg, size_t msglen) {
    reader r;
    const char *v;
    long long x;
    int i;
    memset(d, 0, sizeof *d);
    r.p = text; r.end = text + len; r.line = 0; r.tok = NULL;
#define BAD(...) do { fail(msg, msglen, r.line, __VA_ARGS__); hs_desc_free(d, release); return 1; } while (0)
    v = keyed(&r, "hyperstable_native");
    if (!v) BAD("not a hyperstable native FMU description (expected 'hyperstable_native %d')", HS_DESC_VERSION);
    if (parse_ll(v, 0, INT_MAX, &x) || x != HS_DESC_VERSION)
        BAD("format version %s is not supported; this library reads version %d", v, HS_DESC_VERSION);
    v = keyed(&r, "guid");
    if (!v || !valid_guid(v)) BAD("expected 'guid {...}'");
    strcpy(d->guid, v);
    v = keyed(&r, "kind");
    if (!v || !(d->kind = lookup(v, KINDS, 5)))
        BAD("expected 'kind controller|plant|pi|reference|passthrough'");
    v = keyed(&r, "model");
    if (!v || strlen(v) >= sizeof d->model) BAD("expected 'model NAME'");
    strcpy(d->model, v);
    v = keyed(&r, "n");
    if (!v || parse_ll(v, 1, HS_MAX_CHANNELS, &x)) BAD("expected 'n N' with 1 <= N <= %d", HS_MAX_CHANNELS);
    d->n = (int)x;
    v = keyed(&r, "variables");
    if (!v || parse_ll(v, 1, HS_DESC_MAX_VARS, &x)) BAD("expected 'variables M' with 1 <= M <= %d", HS_DESC_MAX_VARS);
    d->nvars = (int)x;
    d->vars = alloc((size_t)d->nvars, sizeof(hs_desc_var));
    if (!d->vars) BAD("out of memory for %d variables", d->nvars);
    for (i = 0; i < d->nvars; i++) {
        hs_desc_var *var = &d->vars[i];
        char *f[6];
        int k;
        if (next_line(&r) != 1) BAD("expected the variable with value reference %d", i);
        for (k = 0; k < 6; k++) f[k] = token(&r);
        if (!f[5] || r.tok) BAD("expected 'VR TYPE CAUSALITY VARIABILITY NAME START'");
        if (parse_ll(f[0], i, i, &x)) BAD("expected value reference %d, found '%s'", i, f[0]);
        if (!(var->type = lookup(f[1], TYPES, 3))) BAD("unknown type '%s'", f[1]);
        if (!(var->causality = lookup(f[2], CAUS, 3))) BAD("unknown causality '%s'", f[2]);
        if (!(var->variability = lookup(f[3], VARI, 4))) BAD("unknown variability '%s'", f[3]);
        if (parse_name(f[4], var)) BAD("bad variable name '%s'", f[4]);
        if (var->type == HS_T_REAL) {
            if (parse_real(f[5], &var->start_r)) BAD("start of %s is not a number: '%s'", var->name, f[5]);
        } else if (var->type == HS_T_BOOLEAN) {
            if (parse_ll(f[5], 0, 1, &var->start_i)) BAD("start of %s must be 0 or 1: '%s'", var->name, f[5]);
        } else if (parse_ll(f[5], INT_MIN, INT_MAX, &var->start_i)) {
            BAD("start of %s is not a 32-bit integer: '%s'", var->name, f[5]);
        }
    }
    if (d->kind == HS_KIND_REFERENCE) {
        char *k, *a, *b;
        long long rows, cols, j;
        if (next_line(&r) != 1) BAD("expected 'table ROWS COLS'");
        k = token(&r); a = token(&r); b = token(&r);
        if (!k || strcmp(k, "table") || !b || r.tok || parse_ll(a, 1, 100000000, &rows)
            || parse_ll(b, 1, 4096, &cols) || cols != d->n)
            BAD("expected 'table ROWS COLS' with COLS = n = %d", d->n);
        if ((unsigned long long)rows * (unsigned long long)cols > 200000000ull)
            BAD("table of %lld x %lld values is too large (at most 2e8 values)", rows, cols);
        d->rows = rows; d->cols = (int)cols;
        d->table = alloc((size_t)(rows * cols), sizeof(double));
        if (!d->table) BAD("out of memory for the reference table");
        for (j = 0; j < rows; j++) {
            long long c;
            if (next_line(&r) != 1) BAD("expected table row %lld of %lld", j + 1, rows);
            for (c = 0; c < cols; c++)
                if (parse_real(token(&r), &d->table[j * cols + c]) || !isfinite(d->table[j * cols + c])) BAD("table row %lld: value %lld is not a finite number", j + 1, c + 1);
            if (r.tok) BAD("table row %lld has more than %lld values", j + 1, cols);
        }
    } else if (d->kind == HS_KIND_PASSTHROUGH) {
        char *k;
        long long cnt, j, s;
        if (next_line(&r) != 1) BAD("expected 'source K I1 .. IK'");
        k = token(&r);
        if (!k || strcmp(k, "source") || parse_ll(token(&r), 1, HS_MAX_CHANNELS, &cnt))
            BAD("expected 'source K I1 .. IK' with 1 <= K <= %d", HS_MAX_CHANNELS);
        d->n_source = (int)cnt;
        d->source = alloc((size_t)cnt, sizeof(int));
        if (!d->source) BAD("out of memory for the sources");
        for (j = 0; j < cnt; j++) {
            if (parse_ll(token(&r), 0, d->n - 1, &s)) BAD("source %lld must be an input index in [0, %d]", j + 1, d->n - 1);
            d->source[j] = (int)s;
        }
        if (r.tok) BAD("more than %lld sources", cnt);
    }
    if (next_line(&r) != 1 || strcmp(r.buf, "end") != 0) BAD("expected 'end'");
    if (r.p != r.end) { r.line++; BAD("text after 'end'"); }
#undef BAD
    return 0;
}

int hs_desc_load(hs_desc *d, const char *path, hs_alloc_fn alloc, hs_free_fn release,
                 char *msg, size_t msglen) {
    FILE *f = fopen(path, "rb");
    char *text;
    long size;
    size_t got;
    int rc;
    memset(d, 0, sizeof *d);
    if (!f) {
        snprintf(msg, msglen, "cannot open the FMU description %s (%s)", path, strerror(errno));
        return 1;
    }
    if (fseek(f, 0, SEEK_END) != 0 || (size = ftell(f)) < 0 || fseek(f, 0, SEEK_SET) != 0) {
        fclose(f);
        snprintf(msg, msglen, "cannot read the FMU description %s", path);
        return 1;
    }
    if ((unsigned long)size > HS_DESC_MAX_FILE) {
        fclose(f);
        snprintf(msg, msglen, "the FMU description %s has %ld bytes; at most %u are read", path, size,
                 HS_DESC_MAX_FILE);
        return 1;
    }
    text = alloc((size_t)size + 1, 1);
    if (!text) {
        fclose(f);
        snprintf(msg, msglen, "out of memory reading the FMU description (%ld bytes)", size);
        return 1;
    }
    got = fread(text, 1, (size_t)size, f);
    fclose(f);
    if (got != (size_t)size) {
        release(text);
        snprintf(msg, msglen, "the FMU description %s could not be read completely", path);
        return 1;
    }
    rc = hs_desc_parse(d, text, (size_t)size, alloc, release, msg, msglen);
    release(text);
    return rc;
}

static int hexval(char c) {
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

int hs_uri_to_path(const char *uri, char *path, size_t pathlen, char *msg, size_t msglen) {
    const char *p;
    size_t n = 0;
    if (!uri || !*uri) {
        snprintf(msg, msglen, "fmi2Instantiate: fmuResourceLocation is %s; this FMU needs the file: URI of its "
                 "resources folder", uri ? "empty" : "NULL");
        return 1;
    }
    if (strncmp(uri, "file:", 5) != 0 && strncmp(uri, "FILE:", 5) != 0) {
        snprintf(msg, msglen, "fmi2Instantiate: fmuResourceLocation '%.200s' is not a file: URI", uri);
        return 1;
    }
    p = uri + 5;
    if (strncmp(p, "//", 2) == 0) {              /* authority part */
        p += 2;
        if (strncmp(p, "localhost/", 10) == 0) p += 9;
        else if (*p != '/') {
            snprintf(msg, msglen, "fmi2Instantiate: fmuResourceLocation '%.200s' names a host; only local "
                     "file: URIs are supported", uri);
            return 1;
        }
    } else if (*p != '/') {
        snprintf(msg, msglen, "fmi2Instantiate: fmuResourceLocation '%.200s' has no absolute path", uri);
        return 1;
    }
    /* p now starts with '/'; decode percent-escapes */
    while (*p) {
        char c = *p;
        if (c == '%') {
            int hi = hexval(p[1]), lo = hi < 0 ? -1 : hexval(p[2]);
            if (hi < 0 || lo < 0 || (hi == 0 && lo == 0)) {
                snprintf(msg, msglen, "fmi2Instantiate: fmuResourceLocation '%.200s' has a bad percent-escape", uri);
                return 1;
            }
            c = (char)(hi * 16 + lo);
            p += 3;
        } else {
            p++;
        }
        if (n + 1 >= pathlen) {
            snprintf(msg, msglen, "fmi2Instantiate: fmuResourceLocation is longer than %u characters",
                     (unsigned)pathlen);
            return 1;
        }
        path[n++] = c;
    }
    path[n] = '\0';
    /* "/C:/dir" (a Windows drive, also Z: under wine) -> "C:/dir" */
    if (n >= 3 && path[0] == '/' && isalpha((unsigned char)path[1]) && path[2] == ':'
        && (n == 3 || path[3] == '/' || path[3] == '\\')) {
#ifdef _WIN32
        memmove(path, path + 1, n);
        n--;
#endif
    }
    while (n > 1 && (path[n - 1] == '/' || path[n - 1] == '\\')) path[--n] = '\0';
    return 0;
}

uint64_t hs_fnv1a(uint64_t h, const void *data, size_t n)
{
    const unsigned char *p = (const unsigned char *)data;
    size_t i;
    for (i = 0; i < n; i++) { h ^= p[i]; h *= 1099511628211ull; }
    return h;
}
