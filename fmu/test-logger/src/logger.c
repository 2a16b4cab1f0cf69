/* An fmi2CallbackLogger with its real, variadic C signature, for the tests of ofpid-fmu.
 *
 * The FMU calls logger(env, instanceName, status, category, format, ...). This function
 * formats the message with vsnprintf and hands it to the sink stored at the start of the
 * environment, so the Rust side never has to be a variadic function itself. */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>

typedef void (*ofpid_test_sink)(void *env, const char *instance_name, int status,
                                const char *category, const char *format,
                                const char *message);

/* Must be the first member of the componentEnvironment the FMU is given. */
typedef struct {
    ofpid_test_sink sink;
} ofpid_test_env;

void ofpid_test_logger(void *env, const char *instance_name, int status,
                       const char *category, const char *format, ...) {
    char small[512];
    char *text = small;
    va_list ap;
    va_start(ap, format);
    int n = vsnprintf(small, sizeof small, format, ap);
    va_end(ap);
    if (n < 0) {
        small[0] = '\0';
    } else if ((size_t)n >= sizeof small) {
        char *big = malloc((size_t)n + 1);
        if (big != NULL) {
            va_start(ap, format);
            vsnprintf(big, (size_t)n + 1, format, ap);
            va_end(ap);
            text = big;
        }
    }
    ((ofpid_test_env *)env)->sink(env, instance_name, status, category, format, text);
    if (text != small) {
        free(text);
    }
}
