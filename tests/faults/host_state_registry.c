/*
 * host_state_registry.c -- a C host that hands a native controller FMU state objects an
 * importer should not: one whose size field or bytes it overwrote, a foreign object, a
 * pointer it already freed, a state of another instance.  Run under AddressSanitizer
 * with the FMU library built with it too: each must be refused (fmi2Error) without a
 * read or a free of memory the FMU does not own; a good state must still work.
 *
 *   host_state_registry LIB URI GUID
 *
 * Prints "FAIL <what>: got <status>" for each check that fails and "checks N" at the
 * end; exit status 0 when all passed, 1 when one failed, 3 when the library cannot be
 * loaded.
 */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#define FMI_FUNCTIONS(F)                                                                                  \
    F(fmi2Instantiate) F(fmi2FreeInstance) F(fmi2SetupExperiment) F(fmi2EnterInitializationMode)          \
    F(fmi2ExitInitializationMode) F(fmi2Terminate) F(fmi2SetReal) F(fmi2GetReal) F(fmi2DoStep)             \
    F(fmi2GetFMUstate) F(fmi2SetFMUstate) F(fmi2FreeFMUstate) F(fmi2SerializedFMUstateSize)                \
    F(fmi2SerializeFMUstate) F(fmi2DeSerializeFMUstate)

#define DECLARE(name) static name##TYPE *p_##name;
FMI_FUNCTIONS(DECLARE)
#undef DECLARE

static int g_checks = 0, g_failures = 0, g_errors_logged = 0;

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...)
{
    (void)env; (void)name; (void)category;
    if (status >= fmi2Error) g_errors_logged++;
    fprintf(stderr, "%d: %s\n", (int)status, message);   /* the FMU doubles '%': printed as text */
}

static const fmi2CallbackFunctions CB = {logger, calloc, free, NULL, NULL};

static void expect(int ok, const char *what, int got)
{
    g_checks++;
    if (ok) return;
    printf("FAIL %s: got %d\n", what, got);
    g_failures++;
}
#define EXPECT_STATUS(call, want) do { int s_ = (int)(call); expect(s_ == (want), #call, s_); } while (0)

static int load(const char *path)
{
    void *h = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!h) { fprintf(stderr, "dlopen %s: %s\n", path, dlerror()); return 0; }
#define LOOK_UP(name) if (!(*(void **)&p_##name = dlsym(h, #name))) { fprintf(stderr, "missing " #name "\n"); return 0; }
    FMI_FUNCTIONS(LOOK_UP)
#undef LOOK_UP
    return 1;
}

static fmi2Component started(const char *uri, const char *guid, const char *name)
{
    fmi2Component c = p_fmi2Instantiate(name, fmi2CoSimulation, guid, uri, &CB, fmi2False, fmi2False);
    if (!c) return NULL;
    p_fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0);
    p_fmi2EnterInitializationMode(c);
    p_fmi2ExitInitializationMode(c);
    for (int k = 0; k < 5; k++) p_fmi2DoStep(c, (double)k, 1.0, fmi2True);
    return c;
}

/* The size field (total_size) of a state of this library: bytes 16..23 of its header. */
#define SIZE_FIELD 16

/* Set, size and serialise of s: each must give `want`. */
static void all_refused(fmi2Component c, fmi2FMUstate s, const char *what)
{
    size_t n = 0;
    fmi2Byte buf[64];
    int errors = g_errors_logged;
    printf("case %s\n", what);
    EXPECT_STATUS(p_fmi2SetFMUstate(c, s), fmi2Error);
    EXPECT_STATUS(p_fmi2SerializedFMUstateSize(c, s, &n), fmi2Error);
    EXPECT_STATUS(p_fmi2SerializeFMUstate(c, s, buf, sizeof buf), fmi2Error);
    expect(g_errors_logged >= errors + 3, "each refusal logged", g_errors_logged - errors);
}

static void good(fmi2Component c, fmi2FMUstate s)
{
    size_t n = 0;
    EXPECT_STATUS(p_fmi2SetFMUstate(c, s), fmi2OK);
    EXPECT_STATUS(p_fmi2SerializedFMUstateSize(c, s, &n), fmi2OK);
    expect(n > 104, "the state has its header and more", (int)n);
}

int main(int argc, char **argv)
{
    fmi2Component c, other;
    fmi2FMUstate s = NULL, stale, foreign_state, theirs = NULL;
    uint64_t size, saved;
    unsigned char *bytes, keep;
    char *foreign;
    if (argc != 4) { fprintf(stderr, "usage: %s LIB URI GUID\n", argv[0]); return 2; }
    if (!load(argv[1])) return 3;
    c = started(argv[2], argv[3], "victim");
    other = started(argv[2], argv[3], "other");
    if (!c || !other) { printf("FAIL fmi2Instantiate\n"); return 1; }
    EXPECT_STATUS(p_fmi2GetFMUstate(c, &s), fmi2OK);
    good(c, s);
    bytes = (unsigned char *)s;

    /* the size field one byte too large, then very large: the registry's size is used */
    memcpy(&saved, bytes + SIZE_FIELD, 8);
    size = saved + 1;
    memcpy(bytes + SIZE_FIELD, &size, 8);
    all_refused(c, s, "size field one byte too large");
    size = (uint64_t)1 << 40;
    memcpy(bytes + SIZE_FIELD, &size, 8);
    all_refused(c, s, "size field 2^40");
    memcpy(bytes + SIZE_FIELD, &saved, 8);
    good(c, s);

    /* a changed byte in the middle and the last byte: the checksum */
    keep = bytes[saved / 2];
    bytes[saved / 2] ^= 0x5a;
    all_refused(c, s, "a byte in the middle changed");
    bytes[saved / 2] = keep;
    keep = bytes[saved - 1];
    bytes[saved - 1] ^= 0x01;
    all_refused(c, s, "the last byte changed");
    bytes[saved - 1] = keep;
    bytes[0] ^= 0x20;                                                  /* "hSFMUST1" */
    all_refused(c, s, "the magic changed");
    bytes[0] ^= 0x20;
    good(c, s);

    /* a foreign object smaller than a state's header, and one that copies a state's header */
    foreign = malloc(16);
    memset(foreign, 0, 16);
    memcpy(foreign, "HSFMUST1", 8);
    all_refused(c, (fmi2FMUstate)foreign, "a foreign 16-byte object with the magic");
    foreign_state = foreign;
    EXPECT_STATUS(p_fmi2FreeFMUstate(c, &foreign_state), fmi2Error);   /* never freed by the FMU */
    foreign_state = foreign;
    EXPECT_STATUS(p_fmi2GetFMUstate(c, &foreign_state), fmi2Error);    /* nor overwritten */
    expect(foreign_state == foreign, "GetFMUstate left a foreign *FMUstate alone", 0);
    free(foreign);                                                     /* ASan: a double free if it had */

    /* a state of another instance is that instance's */
    EXPECT_STATUS(p_fmi2GetFMUstate(other, &theirs), fmi2OK);
    all_refused(c, theirs, "another instance's state");
    good(other, theirs);

    /* freed once, then again through a stale pointer; and used after the free */
    stale = s;
    EXPECT_STATUS(p_fmi2FreeFMUstate(c, &s), fmi2OK);
    expect(s == NULL, "FreeFMUstate set the pointer to NULL", 0);
    EXPECT_STATUS(p_fmi2FreeFMUstate(c, &stale), fmi2Error);
    all_refused(c, stale, "a freed state");
    EXPECT_STATUS(p_fmi2FreeFMUstate(c, NULL), fmi2OK);                /* FMI 2.0: ignored */

    /* deserialising into a freed pointer makes a new state and does not free the old one again */
    {
        fmi2FMUstate fresh = NULL, target;
        size_t n = 0;
        fmi2Byte *buf;
        EXPECT_STATUS(p_fmi2GetFMUstate(c, &fresh), fmi2OK);
        EXPECT_STATUS(p_fmi2SerializedFMUstateSize(c, fresh, &n), fmi2OK);
        buf = malloc(n);
        EXPECT_STATUS(p_fmi2SerializeFMUstate(c, fresh, buf, n), fmi2OK);
        target = stale;
        EXPECT_STATUS(p_fmi2DeSerializeFMUstate(c, buf, n, &target), fmi2OK);
        expect(target != NULL, "DeSerialize made a state", 0);
        good(c, target);
        EXPECT_STATUS(p_fmi2FreeFMUstate(c, &target), fmi2OK);
        free(buf);
        /* `fresh` is left to fmi2FreeInstance (LeakSanitizer reports it if it is not freed) */
    }
    p_fmi2Terminate(c);
    p_fmi2FreeInstance(c);
    p_fmi2Terminate(other);
    p_fmi2FreeInstance(other);                                         /* frees `theirs` */
    printf("checks %d\n", g_checks);
    return g_failures ? 1 : 0;
}
