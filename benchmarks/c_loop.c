/* The bar to beat: the original robot's loop, a sleep to an absolute deadline
 * each step (clock_nanosleep, TIMER_ABSTIME). Prints the lateness of every
 * wake-up in microseconds, one per line. Usage: c_loop DT_US SECONDS */
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

int main(int argc, char **argv) {
    long dt_ns = (argc > 1 ? atol(argv[1]) : 500) * 1000L;
    double seconds = argc > 2 ? atof(argv[2]) : 30.0;
    long steps = (long)(seconds * 1e9 / dt_ns);
    struct timespec deadline, now;
    clock_gettime(CLOCK_MONOTONIC, &deadline);
    for (long k = 0; k < steps; k++) {
        deadline.tv_nsec += dt_ns;
        while (deadline.tv_nsec >= 1000000000L) { deadline.tv_nsec -= 1000000000L; deadline.tv_sec++; }
        clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &deadline, NULL);
        clock_gettime(CLOCK_MONOTONIC, &now);
        double late_us = (now.tv_sec - deadline.tv_sec) * 1e6 + (now.tv_nsec - deadline.tv_nsec) / 1e3;
        printf("%.3f\n", late_us);
    }
    return 0;
}
