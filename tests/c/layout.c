/*
 * Reads payloads that Rust wrote (tests/tests/contract.rs) through include/encircle.h, and checks
 * their fields: the header's layout is the Rust build's at run time, not only in its static
 * assertions. Keep the expected values in step with written_setpoint and written_swarm there.
 *
 * Usage: layout SETPOINT_FILE SWARM_FILE
 * Prints "Name size alignment" for every payload; exit status 0 iff every field is as expected.
 */
#include <stdio.h>

#include "encircle.h"

static int failures = 0;

#define CHECK(cond)                                                                            \
    do {                                                                                       \
        if (!(cond)) {                                                                         \
            fprintf(stderr, "FAILED: %s\n", #cond);                                            \
            failures++;                                                                        \
        }                                                                                      \
    } while (0)

/* Reads exactly `size` bytes of `path` into `out`; a file of another size is an error. */
static int read_exactly(const char *path, void *out, size_t size) {
    FILE *f = fopen(path, "rb");
    if (f == NULL) {
        perror(path);
        return 0;
    }
    size_t got = fread(out, 1, size, f);
    int extra = fgetc(f);
    fclose(f);
    if (got != size || extra != EOF) {
        fprintf(stderr, "%s: %zu bytes%s, expected %zu\n", path, got, extra == EOF ? "" : "+", size);
        return 0;
    }
    return 1;
}

static void check_setpoint(const EncircleSetpoint *sp) {
    CHECK(sp->uav == 7);
    CHECK(sp->kind == ENCIRCLE_SETPOINT_KIND_MPC);
    CHECK(sp->reply_tick == 41);
    CHECK(sp->seq == UINT64_C(123456789012));
    CHECK(sp->tick == 40 && sp->mpc_tick == 40);
    CHECK(sp->status == ENCIRCLE_SOLVE_STATUS_NUMERICAL_ERROR);
    CHECK(sp->iterations == 17);
    CHECK(sp->cmd[0] == 1.5 && sp->cmd[1] == -2.25);
    CHECK(sp->input[0] == 1.0 && sp->input[3] == 4.0);
    CHECK(sp->lead == 6 && sp->lag == ENCIRCLE_NO_UAV);
    CHECK(sp->flags == (ENCIRCLE_SETPOINT_FALLBACK | ENCIRCLE_SETPOINT_WAITING));
    CHECK(sp->absent == 0 && sp->publish_ns == 0);
}

/* A state sample: the header, then exactly `n` entries (the slice of the state service). */
static void check_swarm(const EncircleStateHeader *s, const EncircleUavState *uavs) {
    CHECK(s->tick == 99);
    CHECK(s->n == 3);
    CHECK(s->run_flags == (ENCIRCLE_RUN_LOCKSTEP | ENCIRCLE_RUN_WAITING));
    CHECK(s->target.vy == 0.25 && s->target.x == 0.0);
    CHECK(uavs[2].flags == (ENCIRCLE_UAV_ACTIVE | ENCIRCLE_UAV_NEAR_MISS));
    CHECK(uavs[2].x == -2.5);
    CHECK(uavs[2].setpoint_tick == ENCIRCLE_NO_SETPOINT);
    CHECK(uavs[0].flags == 0);
}

#define PRINT_SIZE(name, type) printf("%s %zu %zu\n", name, sizeof(type), (size_t)ENCIRCLE_ALIGNOF(type))

int main(int argc, char **argv) {
    struct {
        EncircleStateHeader head;
        EncircleUavState uavs[3];
    } swarm;
    EncircleSetpoint setpoint;
    if (argc != 3) {
        fprintf(stderr, "usage: %s SETPOINT_FILE SWARM_FILE\n", argv[0]);
        return 2;
    }
    if (!read_exactly(argv[1], &setpoint, sizeof setpoint) || !read_exactly(argv[2], &swarm, sizeof swarm)) {
        return 1;
    }
    check_setpoint(&setpoint);
    check_swarm(&swarm.head, swarm.uavs);
    PRINT_SIZE("TargetState", EncircleTargetState);
    PRINT_SIZE("UavState", EncircleUavState);
    PRINT_SIZE("StateHeader", EncircleStateHeader);
    PRINT_SIZE("Setpoint", EncircleSetpoint);
    PRINT_SIZE("FaultCommand", EncircleFaultCommand);
    PRINT_SIZE("LifecycleEvent", EncircleLifecycleEvent);
    {
        char id[13];
        encircle_domain_id(1000u, "r1", id);
        printf("domain-id 1000:r1 %s\n", id);
        encircle_domain_id(4294967295u, "bench.far", id);
        printf("domain-id 4294967295:bench.far %s\n", id);
    }
    return failures == 0 ? 0 : 1;
}
