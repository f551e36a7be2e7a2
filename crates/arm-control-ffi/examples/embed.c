/* The controller as a machine's C code embeds it (crates/arm-control-ffi): the loop of
 * arm-control's examples/embed.rs through the C API.
 *
 * Build once from the three RON texts (settings, robot, hydraulics); start at the machine's
 * measured state; then, every control interval, read the sensors, step, send the valve command
 * and look at the events. The "machine" is the same stand-in as embed.rs's: the first-order
 * model of eq 3.26 for each cylinder (the valve flow follows its reference with time constant
 * tau_v, the piston moves at flow over the scheduled area), integrated in 1 ms steps.
 *
 * Usage: embed SETTINGS.ron ROBOT.ron HYDRAULICS.ron
 * Prints, per control interval, "valves k u1 u2 u3 u4" with the flows' IEEE-754 bits in hex
 * (tests/embed_c.rs compares them with the Rust loop), and the events. */
#include <inttypes.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "arm_control.h"

/* Reads a whole file into a new buffer; returns NULL on failure. */
static char *read_file(const char *path, size_t *len) {
    FILE *f = fopen(path, "rb");
    if (f == NULL) {
        return NULL;
    }
    char *text = NULL;
    if (fseek(f, 0, SEEK_END) == 0) {
        long size = ftell(f);
        if (size > 0 && fseek(f, 0, SEEK_SET) == 0) {
            text = malloc((size_t)size);
            if (text != NULL && fread(text, 1, (size_t)size, f) != (size_t)size) {
                free(text);
                text = NULL;
            }
            *len = (size_t)size;
        }
    }
    fclose(f);
    return text;
}

/* The stand-in machine: the first-order model of each cylinder (eq 3.26). */
typedef struct {
    HacCylinderModel models[HAC_CYLINDERS];
    double lengths[HAC_CYLINDERS];
    double flows[HAC_CYLINDERS];
} StandInMachine;

/* Holds `command` over `h` seconds, as embed.rs's StandInMachine::run. */
static void run(StandInMachine *m, const double command[HAC_CYLINDERS], double h) {
    const int substeps = 20;
    const double dt = h / (double)substeps;
    for (int s = 0; s < substeps; s++) {
        for (int i = 0; i < HAC_CYLINDERS; i++) {
            const HacCylinderModel *c = &m->models[i];
            m->flows[i] += dt / c->valve_time_constant * (command[i] - m->flows[i]);
            const double area =
                m->flows[i] >= 0.0 ? c->cap_area : c->cap_area * c->area_ratio;
            m->lengths[i] += dt * m->flows[i] / area;
        }
    }
}

/* What its sensors read: the lengths (no pressure sensors fitted). */
static HacMeasurement measure(const StandInMachine *m) {
    HacMeasurement out;
    memset(&out, 0, sizeof out);
    for (int i = 0; i < HAC_CYLINDERS; i++) {
        out.lengths[i] = m->lengths[i];
    }
    out.fitted = 0;
    return out;
}

static uint64_t bits(double x) {
    uint64_t u;
    memcpy(&u, &x, sizeof u);
    return u;
}

static int fail(HacController *ctrl, HacStatus status, const char *what) {
    char message[512];
    hac_controller_last_error(ctrl, message, sizeof message);
    fprintf(stderr, "%s: %s: %s\n", what, hac_status_name(status), message);
    hac_controller_free(ctrl);
    return 1;
}

int main(int argc, char **argv) {
    if (argc != 4) {
        fprintf(stderr, "usage: %s SETTINGS.ron ROBOT.ron HYDRAULICS.ron\n", argv[0]);
        return 2;
    }
    size_t len[3] = {0, 0, 0};
    char *text[3];
    for (int i = 0; i < 3; i++) {
        text[i] = read_file(argv[i + 1], &len[i]);
        if (text[i] == NULL) {
            fprintf(stderr, "cannot read %s\n", argv[i + 1]);
            return 2;
        }
    }

    /* 1. Build once. A bad setting is refused with one line naming it. */
    char error[512];
    HacController *ctrl = NULL;
    const char *bad = "(config: (control_interval_s: 0.02, ik: (interval: 0.02), "
                      "mpc: (pump_flow_limit: -1.0)))";
    HacStatus status = hac_controller_new(bad, strlen(bad), text[1], len[1], text[2], len[2],
                                          error, sizeof error, &ctrl);
    if (status != HAC_OK) {
        printf("a bad setting is refused: %s: %s\n", hac_status_name(status), error);
    }
    status = hac_controller_new(text[0], len[0], text[1], len[1], text[2], len[2], error,
                                sizeof error, &ctrl);
    for (int i = 0; i < 3; i++) {
        free(text[i]);
    }
    if (status != HAC_OK) {
        fprintf(stderr, "hac_controller_new: %s: %s\n", hac_status_name(status), error);
        return 1;
    }
    HacMachineInfo info;
    status = hac_controller_machine(ctrl, &info, sizeof info);
    if (status != HAC_OK) {
        return fail(ctrl, status, "hac_controller_machine");
    }

    /* 2. Start at the machine's measured state (at rest). */
    StandInMachine machine;
    for (int i = 0; i < HAC_CYLINDERS; i++) {
        machine.models[i] = info.cylinders[i];
        machine.lengths[i] = info.home_lengths[i];
        machine.flows[i] = 0.0;
    }
    HacMeasurement m = measure(&machine);
    status = hac_controller_reset(ctrl, &m, sizeof m);
    if (status != HAC_OK) {
        return fail(ctrl, status, "hac_controller_reset");
    }

    /* 3. Every interval: measure, step, send, look at the events. */
    const double h = info.control_interval_s;
    const struct {
        double duration;
        double velocity[HAC_COMMAND_LEN];
    } script[3] = {
        {2.0, {0.1, 0.0, 0.0}}, /* right at 0.1 m/s for 2 s */
        {2.0, {0.0, 0.1, 0.0}}, /* then up */
        {1.0, {0.0, 0.0, 0.0}}, /* then release the sticks: the arm holds */
    };
    double t = 0.0;
    long k = 0;
    for (int s = 0; s < 3; s++) {
        const long n = lround(script[s].duration / h);
        for (long j = 0; j < n; j++) {
            m = measure(&machine);
            /* A lost sample: the supervisor bridges it with its valve model. */
            if (fabs(t - 1.0) < 1e-9) {
                m.lengths[2] = NAN;
            }
            double valves[HAC_CYLINDERS];
            status = hac_controller_step(ctrl, t, &m, sizeof m, script[s].velocity,
                                         HAC_COMMAND_LEN, valves, HAC_CYLINDERS);
            if (status != HAC_OK) {
                return fail(ctrl, status, "hac_controller_step");
            }
            printf("valves %ld %016" PRIx64 " %016" PRIx64 " %016" PRIx64 " %016" PRIx64 "\n",
                   k, bits(valves[0]), bits(valves[1]), bits(valves[2]), bits(valves[3]));
            HacReport report;
            status = hac_controller_report(ctrl, &report, sizeof report);
            if (status != HAC_OK) {
                return fail(ctrl, status, "hac_controller_report");
            }
            for (uint32_t e = 0; e < report.event_count; e++) {
                char event[256];
                if (hac_controller_event(ctrl, e, event, sizeof event) == HAC_OK &&
                    strstr(event, "CartesianLimit") == NULL) {
                    printf("  event: %s\n", event);
                }
            }
            run(&machine, valves, h);
            t += h;
            k++;
        }
        printf("t = %.2f s: lengths %.4f %.4f %.4f %.4f m\n", t, machine.lengths[0],
               machine.lengths[1], machine.lengths[2], machine.lengths[3]);
    }

    /* The emergency stop: latched, zero flow from the next step on, released with the
     * joystick neutral. */
    const double neutral[HAC_COMMAND_LEN] = {0.0, 0.0, 0.0};
    hac_controller_operator_stop(ctrl);
    m = measure(&machine);
    double valves[HAC_CYLINDERS];
    status = hac_controller_step(ctrl, t, &m, sizeof m, neutral, HAC_COMMAND_LEN, valves,
                                 HAC_CYLINDERS);
    uint8_t latched = 0, released = 0;
    hac_controller_operator_stop_latched(ctrl, &latched);
    hac_controller_release_operator_stop(ctrl, neutral, HAC_COMMAND_LEN, &released);
    printf("emergency stop: latched %u, flows %g %g %g %g, released %u\n", latched, valves[0],
           valves[1], valves[2], valves[3], released);
    hac_controller_free(ctrl);
    return status == HAC_OK ? 0 : 1;
}
