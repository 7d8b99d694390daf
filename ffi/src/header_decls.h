/*
 * libencircle: the C ABI of an Encircle run, for a bench's own plant or controller (C11 or
 * C++11). Link with -lencircle (pkg-config --cflags --libs encircle). docs/LIBRARY.md is the
 * guide; examples/c/plant.c and examples/cpp/agent.cpp are complete programs.
 *
 * GENERATED from the library (ffi/src/header.rs): do not edit. Regenerate with
 *     ENCIRCLE_BLESS=1 cargo test --release -p encircle-ffi
 * (that test fails when this file drifts; the layouts at its end are asserted at compile time).
 *
 * Conventions, for every function:
 * - A call returns an EncircleStatus; on anything but ENCIRCLE_OK, encircle_last_error() gives
 *   the calling thread's message: what differs, and what to do.
 * - No call panics, aborts or throws: an internal error is ENCIRCLE_PANIC.
 * - A string argument is NUL-terminated UTF-8, read during the call only.
 * - An array argument `double x[2]` points to 2 doubles, valid for the call only.
 * - A handle (EncirclePlant *, EncircleAgent *) is owned by the caller from its _open to its
 *   _close; it is used by one thread at a time.
 */
#ifndef ENCIRCLE_LIB_H
#define ENCIRCLE_LIB_H

#include "encircle.h"

#ifdef __cplusplus
extern "C" {
#endif

/* What a call did. */
typedef enum EncircleStatus {
    ENCIRCLE_OK = 0,
    /* A NULL pointer, a run id that is not one, a UAV out of range, a callback missing. */
    ENCIRCLE_INVALID_ARGUMENT = 1,
    /* No run of that id for this user on this host (or it is another user's). */
    ENCIRCLE_NO_RUN = 2,
    /* The run's scenario cannot be read or is invalid. */
    ENCIRCLE_SCENARIO = 3,
    /* The shared-memory transport failed. */
    ENCIRCLE_TRANSPORT = 4,
    /* Another live process holds the seat (a second plant, a second agent of the UAV). */
    ENCIRCLE_TAKEN = 5,
    /* Not every expected subscriber connected within timing.startup_timeout. */
    ENCIRCLE_STARTUP_TIMEOUT = 6,
    /* No state came within the timeout. */
    ENCIRCLE_TIMEOUT = 7,
    /* The run is over: the plant published its END sample. */
    ENCIRCLE_ENDED = 8,
    /* Not valid now: an answer before any state, or a second answer to one state. */
    ENCIRCLE_SEQUENCE = 9,
    /* An internal error, caught at the ABI: only close the handle. */
    ENCIRCLE_PANIC = 10
} EncircleStatus;

/* The calling thread's last error message ("" if none). Valid until the next call of the
   library on this thread. */
const char *encircle_last_error(void);
/* A status's name: a static string. */
const char *encircle_status_name(EncircleStatus status);

/* ---- Plant side: the bench's vehicles under the plant's rules. ---------------------------
   The library does the protocol: the run's services, the subscriber wait and announcement,
   the accept rules, the zero-order hold, failsafe, removal, rejoin, landing, the faults a plant
   applies (setpoint drop and delay, sensor faults on what the bench measures, garbage, gusts),
   lockstep's answer rule or realtime's absolute deadlines, START/STOP/SHUTDOWN and END. The
   bench supplies its vehicles as an EncircleVehicleModel. */

typedef struct EncirclePlant EncirclePlant;

typedef enum EncircleVehicle {
    /* Qball-X4 with its autopilot: state x, y, vx, vy; command Xd, Yd. */
    ENCIRCLE_VEHICLE_QBALL = 0,
    /* Unicycle: state x, y, theta, V; command omega, a. */
    ENCIRCLE_VEHICLE_UNICYCLE = 1
} EncircleVehicle;

/* What the vehicles' sensors measure at a tick, and the command applied over the next step. */
typedef struct EncircleMeasured {
    double x, y;      /* position, m */
    double vx, vy;    /* velocity, m/s */
    double theta;     /* heading, rad */
    double speed;     /* m/s */
    double applied[2];/* the command as the vehicle applies it (after its own bounds) */
} EncircleMeasured;

/* The run's scenario, as a model needs it. */
typedef struct EncirclePlantInfo {
    uint32_t n;               /* vehicles 0..n */
    EncircleVehicle vehicle;
    uint32_t lockstep;        /* 1 in lockstep mode, 0 in realtime */
    uint32_t _reserved;
    double tick_s;            /* the plant's period T, s: the step length h */
    uint64_t total_ticks;
    /* plant.qball: x'' = -kx x - cx x' + bx u per axis (eq. 36) */
    double qball_kx, qball_cx, qball_bx, qball_ky, qball_cy, qball_by;
    /* plant.unicycle: the bounds the vehicle enforces, its initial speed and heading */
    double unicycle_v_min, unicycle_v_max, unicycle_a_max, unicycle_w_max;
    double unicycle_initial_speed, unicycle_initial_heading;
} EncirclePlantInfo;

/* The bench's vehicles, as callbacks over its own state `user`. Called on the thread of
   encircle_plant_run, between two samples, never concurrently; array pointers are valid for the
   call only; i is in 0..n. land and take_off may be NULL; the others are required. A model that
   steps by T with a held input (an FMU, a rig's own loop) fits these calls. */
typedef struct EncircleVehicleModel {
    void *user;
    /* The command vehicle i holds before its first setpoint: write cmd[0..2]. */
    void (*initial_command)(void *user, uint32_t i, double cmd[2]);
    /* Step vehicle i over h s with cmd held and the external acceleration accel (a gust's F/m
       plus the rotor wash, m/s^2) held over the step. */
    void (*step)(void *user, uint32_t i, const double cmd[2], const double accel[2], double h);
    /* Vehicle i's failsafe command, hover[0..2] its hover point (its position on entering):
       write cmd[0..2]. Asked on entering failsafe and before every step in failsafe. */
    void (*failsafe_command)(void *user, uint32_t i, const double hover[2], double h,
                             double cmd[2]);
    /* Vehicle i is on the ground: it comes to rest (it is not stepped until it takes off). */
    void (*land)(void *user, uint32_t i);
    /* Vehicle i takes off from where it landed. */
    void (*take_off)(void *user, uint32_t i);
    /* What vehicle i's sensors measure now, holding cmd: write *out. */
    void (*measure)(void *user, uint32_t i, const double cmd[2], EncircleMeasured *out);
} EncircleVehicleModel;

/* How the plant's run ended, and what it saw. */
typedef struct EncirclePlantReport {
    uint32_t completed;       /* 1: every tick simulated; 0: SHUTDOWN, SIGINT or SIGTERM */
    uint32_t _reserved;
    uint64_t ticks;
    uint64_t failsafe_entries, rejected_setpoints, dropped_setpoints, delayed_setpoints;
    uint64_t removals, rejoins, landings;
    uint64_t lockstep_timeouts;
    uint64_t overruns;        /* realtime: wake-ups more than one period late */
    /* response times (state publish -> setpoint publish) of the setpoints taken, ns */
    uint64_t response_count, response_p50_ns, response_p99_ns, response_max_ns;
} EncirclePlantReport;

/* Opens the plant's seat of run `run_id` (as `encircle run --external-plant --run-id ID`
   printed it). `scenario`: a resolved scenario file, or NULL for the one the launcher left in
   the run's directory. Nothing is created on the transport until encircle_plant_run. On
   ENCIRCLE_OK, *out is a handle to free with encircle_plant_close. */
EncircleStatus encircle_plant_open(const char *run_id, const char *scenario,
                                   EncirclePlant **out);
/* The run's scenario as a model needs it. */
EncircleStatus encircle_plant_info(const EncirclePlant *plant, EncirclePlantInfo *out);
/* Vehicle i's initial position (plant.initial), into xy[0..2]. */
EncircleStatus encircle_plant_initial(const EncirclePlant *plant, uint32_t i, double xy[2]);
/* Flies the run with the bench's vehicles until its end (every tick, a SHUTDOWN, SIGINT or
   SIGTERM): blocks. `model` and its callbacks and user stay valid for the call. `report` may be
   NULL; otherwise it is written on ENCIRCLE_OK. The plant's node is named "plant". */
EncircleStatus encircle_plant_run(EncirclePlant *plant, const EncircleVehicleModel *model,
                                  EncirclePlantReport *report);
/* Frees a handle (NULL: nothing); it is invalid after. */
void encircle_plant_close(EncirclePlant *plant);

/* ---- Agent side: the bench's controller in one UAV's seat. -------------------------------
   Open a UAV's seat, wait for a state (a view of the swarm), answer it: a setpoint or a skip,
   one answer per state, on the control grid the view reports. */

typedef struct EncircleAgent EncircleAgent;

/* The run's scenario, as a controller needs it. */
typedef struct EncircleAgentInfo {
    uint32_t n;               /* UAVs 0..n */
    uint32_t uav;             /* this seat's */
    uint32_t lockstep;        /* 1 in lockstep mode */
    EncircleVehicle vehicle;
    double tick_s;            /* the plant's period T, s */
    uint64_t mpc_every;       /* plant ticks per control period Tc/T */
    double r_d, phi_d, gamma; /* swarm.r_d (m), swarm.phi_d (rad/s), swarm.gamma */
    double v1_max, v2_max;    /* controller.v1_max, v2_max: the MPC's input bounds */
    /* controller.model: the Qball-X4 model the controller assumes */
    double model_kx, model_cx, model_bx, model_ky, model_cy, model_by;
    double setpoint_timeout_s;/* timing.setpoint_timeout */
} EncircleAgentInfo;

/* One state sample as the agent sees it. The pointers are into shared memory, valid until the
   next encircle_agent_wait or encircle_agent_close on this agent; copy what you keep. */
typedef struct EncircleView {
    const EncircleStateHeader *header;
    const EncircleUavState *uavs;   /* n entries: uavs[i] is UAV i */
    uint32_t n;
    /* 1 if this tick is one of this UAV's releases on the control grid (timing.releases):
       the answer is then an MPC setpoint; otherwise an inner-loop one. 0 while WAITING. */
    uint32_t release;
    /* The release tick the next setpoint holds (this tick on a release). */
    uint64_t mpc_tick;
} EncircleView;

/* Opens UAV `uav`'s seat of run `run_id` (the launcher started with `--external-agent UAV`):
   its setpoint publisher, then its state subscriber (the plant counts it). The node is named
   "agent-UAV". On ENCIRCLE_OK, *out is a handle to free with encircle_agent_close. */
EncircleStatus encircle_agent_open(const char *run_id, uint32_t uav, EncircleAgent **out);
/* The run's scenario as a controller needs it. */
EncircleStatus encircle_agent_info(const EncircleAgent *agent, EncircleAgentInfo *out);
/* Waits up to timeout_s for the next state sample (the newest, if several came) and fills
   *view. ENCIRCLE_TIMEOUT: none came; ENCIRCLE_ENDED: the run is over (END sample). A sample
   that breaks the accept rules is dropped and counted, never handed out. */
EncircleStatus encircle_agent_wait(EncircleAgent *agent, double timeout_s, EncircleView *view);
/* Answers the viewed state with the command cmd (Xd, Yd for the Qball-X4; omega, a for the
   unicycle). ENCIRCLE_SEQUENCE: no state to answer, or it was answered already. */
EncircleStatus encircle_agent_publish(EncircleAgent *agent, const double cmd[2]);
/* Answers the viewed state without a command: the plant keeps the held one (and, in lockstep,
   counts the answer). */
EncircleStatus encircle_agent_skip(EncircleAgent *agent);
/* Frees a handle (NULL: nothing); it is invalid after. */
void encircle_agent_close(EncircleAgent *agent);

