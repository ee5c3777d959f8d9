/*
 * hs_fmu_desc.h -- the FMU description of a native hyperstable FMU: what
 * resources/hyperstable_native.txt says (kind, GUID, every variable with its value
 * reference, type, causality, variability, name and start value, plus the
 * reference table or the pass-through sources), parsed strictly.
 *
 * The file is written by controller_fmu/native/export.py from the interface tables
 * of controller_fmu/interface.py (value reference = index in the table).  Format,
 * version 1 (ASCII, one record a line, fields separated by one space, every line
 * ends with '\n', nothing after "end"):
 *
 *   hyperstable_native 1
 *   guid {8-4-4-4-12 hex}
 *   kind controller|plant|pi|reference|passthrough
 *   model NAME              registry name of the plant; "-" for the other kinds
 *   n N                     channels (controller, pi, reference), n_u (plant), inputs (passthrough)
 *   variables M
 *   VR TYPE CAUSALITY VARIABILITY NAME START      M lines, VR = 0 .. M-1 in order
 *   table ROWS COLS         reference only; then ROWS lines of COLS numbers
 *   source K I1 .. IK       passthrough only: output j copies input Ij (0-based)
 *   end
 *
 * TYPE is Real, Integer or Boolean; CAUSALITY input, output or parameter;
 * VARIABILITY continuous, discrete, fixed or tunable; START a number as C's strtod
 * reads it (Real: 17 significant digits, so the round trip is exact; inf and -inf
 * for unbounded parameters, never nan), an integer
 * (Integer) or 0/1 (Boolean).  Names are FMI names without spaces ("r[1]", "Ts").
 */
#ifndef HS_FMU_DESC_H
#define HS_FMU_DESC_H

#include <stddef.h>
#include <stdint.h>

#define HS_DESC_VERSION 1
#define HS_DESC_MAX_FILE (512u * 1024u * 1024u)   /* largest description file read */
#define HS_DESC_MAX_VARS 100000
#define HS_DESC_MAX_NAME 64

enum { HS_KIND_CONTROLLER = 1, HS_KIND_PLANT, HS_KIND_PI, HS_KIND_REFERENCE, HS_KIND_PASSTHROUGH };
enum { HS_T_REAL = 1, HS_T_INTEGER, HS_T_BOOLEAN };
enum { HS_C_INPUT = 1, HS_C_OUTPUT, HS_C_PARAMETER };
enum { HS_V_CONTINUOUS = 1, HS_V_DISCRETE, HS_V_FIXED, HS_V_TUNABLE };

typedef struct {
    int type, causality, variability;
    int channel;                       /* 0-based index in brackets, -1 for scalars */
    char name[HS_DESC_MAX_NAME];       /* FMI name */
    char key[HS_DESC_MAX_NAME];        /* name before '[' */
    double start_r;                    /* start of a Real */
    long long start_i;                 /* start of an Integer / Boolean */
} hs_desc_var;

/* Memory callbacks: the importer's allocateMemory (calloc semantics) and freeMemory. */
typedef void *(*hs_alloc_fn)(size_t nobj, size_t size);
typedef void (*hs_free_fn)(void *obj);

typedef struct {
    int kind;
    char guid[64];
    char model[64];
    int n;
    int nvars;
    hs_desc_var *vars;
    long long rows;                    /* reference */
    int cols;
    double *table;                     /* rows * cols, row-major */
    int n_source;                      /* passthrough */
    int *source;
} hs_desc;

/* Parse text[len] (need not be terminated).  0 on success; 1 with a one-line message
 * naming the line.  On failure nothing stays allocated. */
int hs_desc_parse(hs_desc *d, const char *text, size_t len, hs_alloc_fn alloc, hs_free_fn release,
                  char *msg, size_t msglen);

/* Read and parse the file at path. */
int hs_desc_load(hs_desc *d, const char *path, hs_alloc_fn alloc, hs_free_fn release,
                 char *msg, size_t msglen);

void hs_desc_free(hs_desc *d, hs_free_fn release);

/* Convert an FMI resource location (file:///path, file:/path, file://localhost/path,
 * file:///C:/path; percent-escapes decoded) into a path.  0 ok, 1 with a message. */
int hs_uri_to_path(const char *uri, char *path, size_t pathlen, char *msg, size_t msglen);

/* FNV-1a (64-bit) of n bytes, continuing from hash h (HS_FNV_BASIS to start): the checksum of
 * the FMU states of both FMI layers (a change of any one byte changes it: each step is a bijection). */
#define HS_FNV_BASIS 14695981039346656037ull
uint64_t hs_fnv1a(uint64_t h, const void *data, size_t n);

#endif /* HS_FMU_DESC_H */
