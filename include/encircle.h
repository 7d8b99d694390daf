/*
 * The shared-memory payloads of Encircle, for C and C++ benches (C11 or C++11).
 *
 * GENERATED from the Rust types (runtime/src/contract.rs): do not edit. Regenerate with
 *     encircle contract --c-header > include/encircle.h
 * (the test tests/tests/contract.rs fails when this file drifts; ENCIRCLE_BLESS=1 rewrites it).
 *
 * Every payload is plain data (fixed-width integers and doubles, no padding), laid out as the
 * Rust #[repr(C)] type; the static assertions check size, alignment and every offset against
 * what the Rust build measured. A service carries the payload's type name (*_TYPE_NAME), size
 * and alignment, and the user header "()" (size 0, alignment 1): open it with exactly these.
 * The state service is the exception: its payload is a slice of N EncircleUavState (N the
 * run's swarm size; iceoryx2 records the element's type name, size and alignment) under the
 * user header EncircleStateHeader (ENCIRCLE_STATE_*).
 * The service names and creation parameters of a run: `encircle contract --json`, and
 * docs/PROTOCOL.md, "Payloads and services".
 */
#ifndef ENCIRCLE_H
#define ENCIRCLE_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
#define ENCIRCLE_STATIC_ASSERT(cond, msg) static_assert(cond, msg)
#define ENCIRCLE_ALIGNOF(type) alignof(type)
#else
#define ENCIRCLE_STATIC_ASSERT(cond, msg) _Static_assert(cond, msg)
#define ENCIRCLE_ALIGNOF(type) _Alignof(type)
#endif

#define ENCIRCLE_VERSION "0.1.0"

/* Constants (msg). */
#define ENCIRCLE_MAX_UAVS UINT32_C(4096)
#define ENCIRCLE_NO_SETPOINT UINT64_C(18446744073709551615)
#define ENCIRCLE_NO_UAV UINT32_C(4294967295)
#define ENCIRCLE_PLANT UINT32_C(4294967294)
#define ENCIRCLE_MAX_POSITION 10000.0
#define ENCIRCLE_MAX_SPEED 1000.0

/* uav: bits of UavState.flags (msg::flags). */
#define ENCIRCLE_UAV_ACTIVE UINT32_C(1)
#define ENCIRCLE_UAV_FAILSAFE UINT32_C(2)
#define ENCIRCLE_UAV_STALE_SETPOINT UINT32_C(4)
#define ENCIRCLE_UAV_INVALID_SETPOINT UINT32_C(8)
#define ENCIRCLE_UAV_INVALID_STATE UINT32_C(16)
#define ENCIRCLE_UAV_REMOVED UINT32_C(32)
#define ENCIRCLE_UAV_NEAR_MISS UINT32_C(64)
#define ENCIRCLE_UAV_LANDING UINT32_C(128)
#define ENCIRCLE_UAV_LANDED UINT32_C(256)

/* run: bits of StateHeader.run_flags (msg::run_flags). */
#define ENCIRCLE_RUN_END UINT32_C(1)
#define ENCIRCLE_RUN_LOCKSTEP UINT32_C(2)
#define ENCIRCLE_RUN_WAITING UINT32_C(4)

/* setpoint: bits of Setpoint.flags (msg::setpoint_flags). */
#define ENCIRCLE_SETPOINT_HOLD UINT32_C(1)
#define ENCIRCLE_SETPOINT_FALLBACK UINT32_C(2)
#define ENCIRCLE_SETPOINT_DELAYED_STATE UINT32_C(4)
#define ENCIRCLE_SETPOINT_DROPPED_STATE UINT32_C(8)
#define ENCIRCLE_SETPOINT_WAITING UINT32_C(16)
#define ENCIRCLE_SETPOINT_FAST_PATH UINT32_C(32)

/* control: event ids of the control service (msg::control). */
#define ENCIRCLE_CONTROL_START UINT32_C(1)
#define ENCIRCLE_CONTROL_STOP UINT32_C(2)
#define ENCIRCLE_CONTROL_SHUTDOWN UINT32_C(3)

/* fault_source: values of FaultCommand.source (msg::fault_source). */
#define ENCIRCLE_FAULT_SOURCE_TIMELINE UINT32_C(0)
#define ENCIRCLE_FAULT_SOURCE_INJECT UINT32_C(1)

/* SetpointKind: the values of Setpoint.kind (a uint32_t). */
typedef enum EncircleSetpointKind {
    ENCIRCLE_SETPOINT_KIND_INNER = 0,
    ENCIRCLE_SETPOINT_KIND_MPC = 1,
    ENCIRCLE_SETPOINT_KIND_SKIP = 2,
} EncircleSetpointKind;

/* SolveStatus: the values of Setpoint.status (a uint32_t). */
typedef enum EncircleSolveStatus {
    ENCIRCLE_SOLVE_STATUS_SOLVED = 0,
    ENCIRCLE_SOLVE_STATUS_ALMOST_SOLVED = 1,
    ENCIRCLE_SOLVE_STATUS_INFEASIBLE = 2,
    ENCIRCLE_SOLVE_STATUS_MAX_ITERATIONS = 3,
    ENCIRCLE_SOLVE_STATUS_MAX_TIME = 4,
    ENCIRCLE_SOLVE_STATUS_NUMERICAL_ERROR = 5,
    ENCIRCLE_SOLVE_STATUS_INVALID_INPUT = 6,
} EncircleSolveStatus;

/* FaultKind: the values of FaultCommand.kind (a uint32_t). */
typedef enum EncircleFaultKind {
    ENCIRCLE_FAULT_KIND_AGENT_CRASH = 1,
    ENCIRCLE_FAULT_KIND_AGENT_STALL = 2,
    ENCIRCLE_FAULT_KIND_SETPOINT_DROP = 3,
    ENCIRCLE_FAULT_KIND_STATE_DROP = 4,
    ENCIRCLE_FAULT_KIND_SETPOINT_DELAY = 5,
    ENCIRCLE_FAULT_KIND_STATE_DELAY = 6,
    ENCIRCLE_FAULT_KIND_SENSOR_NOISE = 7,
    ENCIRCLE_FAULT_KIND_SENSOR_BIAS = 8,
    ENCIRCLE_FAULT_KIND_SENSOR_STUCK = 9,
    ENCIRCLE_FAULT_KIND_GARBAGE = 10,
    ENCIRCLE_FAULT_KIND_WIND_GUST = 11,
    ENCIRCLE_FAULT_KIND_PLANT_CRASH = 12,
    ENCIRCLE_FAULT_KIND_LINK_CUT = 13,
    ENCIRCLE_FAULT_KIND_HOST_CRASH = 14,
} EncircleFaultKind;

/* LifecycleKind: the values of LifecycleEvent.kind (a uint32_t). */
typedef enum EncircleLifecycleKind {
    ENCIRCLE_LIFECYCLE_KIND_PROCESS_EXIT = 1,
    ENCIRCLE_LIFECYCLE_KIND_PROCESS_RESTART = 2,
    ENCIRCLE_LIFECYCLE_KIND_LINK_DOWN = 3,
    ENCIRCLE_LIFECYCLE_KIND_LINK_UP = 4,
    ENCIRCLE_LIFECYCLE_KIND_SIDE_READY = 5,
    ENCIRCLE_LIFECYCLE_KIND_PEER_REFUSED = 6,
} EncircleLifecycleKind;

/* Service names: printf patterns of the run id (%s) and the setpoint service's index g (%u).
   Setpoint service g carries a slice of up to `batch` EncircleSetpoint (swarm.agents_per_process;
   1, and g the UAV index, with one agent per UAV): those of UAVs g*batch .. (g+1)*batch. */
#define ENCIRCLE_SERVICE_STATE "encircle/%s/state"
#define ENCIRCLE_SERVICE_SETPOINT_GROUP "encircle/%s/setpoint/%u"
#define ENCIRCLE_SERVICE_SETPOINT "encircle/%s/setpoint"
#define ENCIRCLE_SERVICE_CONTROL "encircle/%s/control"
#define ENCIRCLE_SERVICE_FAULT "encircle/%s/fault"
#define ENCIRCLE_SERVICE_LIFECYCLE "encircle/%s/lifecycle"

/* The user header of every publish-subscribe service but the state's. */
#define ENCIRCLE_USER_HEADER_TYPE_NAME "()"
#define ENCIRCLE_USER_HEADER_SIZE 0
#define ENCIRCLE_USER_HEADER_ALIGN 1

/* The state service: a slice of N EncircleUavState under an EncircleStateHeader. */
#define ENCIRCLE_STATE_PAYLOAD_TYPE_NAME ENCIRCLE_UAV_STATE_TYPE_NAME
#define ENCIRCLE_STATE_USER_HEADER_TYPE_NAME ENCIRCLE_STATE_HEADER_TYPE_NAME

/* The domain of a run (docs/PROTOCOL.md §2). A user's runs live in a runtime root only that user
   can enter: ENCIRCLE_XDG_SUBDIR under $XDG_RUNTIME_DIR when that is an absolute path, else
   ENCIRCLE_TMP_ROOT_FORMAT with the process's effective uid; at most ENCIRCLE_MAX_ROOT_LEN bytes
   with its trailing '/'. Domain `key` (the run id, or "<run id>.far" for the far side of a link)
   of user `uid` has the id encircle_domain_id(uid, key): its directory is <root>/<id>/ (the
   iceoryx2 root path, with the '/') and its iceoryx2 prefix is ENCIRCLE_PREFIX_FORMAT. */
#define ENCIRCLE_XDG_SUBDIR "encircle"
#define ENCIRCLE_TMP_ROOT_FORMAT "/tmp/encircle-%u"
#define ENCIRCLE_PREFIX_FORMAT "iox2_e%s_"
#define ENCIRCLE_MAX_ROOT_LEN 39
#define ENCIRCLE_DOMAIN_ID_LEN 12

/* The id of domain `key` of user `uid`: the low 48 bits of 64-bit FNV-1a over the bytes of
   "<uid>:<key>" (uid in decimal), as 12 lower-case hex digits and a NUL in `out`. */
static inline void encircle_domain_id(uint32_t uid, const char *key, char out[13]) {
    static const char hex[] = "0123456789abcdef";
    char digits[11];
    int n = 0, i;
    uint64_t h = UINT64_C(0xcbf29ce484222325);
    do {
        digits[n++] = (char)('0' + uid % 10u);
        uid /= 10u;
    } while (uid != 0u);
    while (n > 0) {
        h = (h ^ (uint8_t)digits[--n]) * UINT64_C(0x100000001b3);
    }
    h = (h ^ (uint8_t)':') * UINT64_C(0x100000001b3);
    for (; *key != '\0'; ++key) {
        h = (h ^ (uint8_t)*key) * UINT64_C(0x100000001b3);
    }
    for (i = 11; i >= 0; --i) {
        out[i] = hex[h & 0xfu];
        h >>= 4;
    }
    out[12] = '\0';
}

/* TargetState: 48 bytes, aligned to 8. */
#define ENCIRCLE_TARGET_STATE_TYPE_NAME "encircle::msg::TargetState::v1"
#define ENCIRCLE_TARGET_STATE_SIZE 48
#define ENCIRCLE_TARGET_STATE_ALIGN 8
typedef struct EncircleTargetState {
    double x;
    double y;
    double vx;
    double vy;
    double ax;
    double ay;
} EncircleTargetState;
ENCIRCLE_STATIC_ASSERT(sizeof(EncircleTargetState) == 48, "EncircleTargetState: size");
ENCIRCLE_STATIC_ASSERT(ENCIRCLE_ALIGNOF(EncircleTargetState) == 8, "EncircleTargetState: alignment");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleTargetState, x) == 0, "EncircleTargetState.x: offset");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleTargetState, y) == 8, "EncircleTargetState.y: offset");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleTargetState, vx) == 16, "EncircleTargetState.vx: offset");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleTargetState, vy) == 24, "EncircleTargetState.vy: offset");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleTargetState, ax) == 32, "EncircleTargetState.ax: offset");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleTargetState, ay) == 40, "EncircleTargetState.ay: offset");

/* UavState: 96 bytes, aligned to 8. */
#define ENCIRCLE_UAV_STATE_TYPE_NAME "encircle::msg::UavState::v2"
#define ENCIRCLE_UAV_STATE_SIZE 96
#define ENCIRCLE_UAV_STATE_ALIGN 8
typedef struct EncircleUavState {
    double x;
    double y;
    double vx;
    double vy;
    double theta;
    double speed;
    double applied[2];
    uint64_t setpoint_tick;
    uint64_t setpoint_mpc_tick;
    uint64_t stamp_tick;
    uint32_t flags;
    uint32_t dropped_setpoints;
} EncircleUavState;
ENCIRCLE_STATIC_ASSERT(sizeof(EncircleUavState) == 96, "EncircleUavState: size");
ENCIRCLE_STATIC_ASSERT(ENCIRCLE_ALIGNOF(EncircleUavState) == 8, "EncircleUavState: alignment");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleUavState, x) == 0, "EncircleUavState.x: offset");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleUavState, y) == 8, "EncircleUavState.y: offset");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleUavState, vx) == 16, "EncircleUavState.vx: offset");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleUavState, vy) == 24, "EncircleUavState.vy: offset");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleUavState, theta) == 32, "EncircleUavState.theta: offset");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleUavState, speed) == 40, "EncircleUavState.speed: offset");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleUavState, applied) == 48, "EncircleUavState.applied: offset");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleUavState, setpoint_tick) == 64, "EncircleUavState.setpoint_tick: offset");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleUavState, setpoint_mpc_tick) == 72, "EncircleUavState.setpoint_mpc_tick: offset");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleUavState, stamp_tick) == 80, "EncircleUavState.stamp_tick: offset");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleUavState, flags) == 88, "EncircleUavState.flags: offset");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleUavState, dropped_setpoints) == 92, "EncircleUavState.dropped_setpoints: offset");

/* StateHeader: 96 bytes, aligned to 8. */
#define ENCIRCLE_STATE_HEADER_TYPE_NAME "encircle::msg::StateHeader::v1"
#define ENCIRCLE_STATE_HEADER_SIZE 96
#define ENCIRCLE_STATE_HEADER_ALIGN 8
typedef struct EncircleStateHeader {
    uint64_t tick;
    uint64_t t_ns;
    uint64_t wake_ns;
    uint64_t publish_ns;
    uint64_t ideal_ns;
    uint32_t n;
    uint32_t run_flags;
    EncircleTargetState target;
} EncircleStateHeader;
ENCIRCLE_STATIC_ASSERT(sizeof(EncircleStateHeader) == 96, "EncircleStateHeader: size");
ENCIRCLE_STATIC_ASSERT(ENCIRCLE_ALIGNOF(EncircleStateHeader) == 8, "EncircleStateHeader: alignment");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleStateHeader, tick) == 0, "EncircleStateHeader.tick: offset");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleStateHeader, t_ns) == 8, "EncircleStateHeader.t_ns: offset");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleStateHeader, wake_ns) == 16, "EncircleStateHeader.wake_ns: offset");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleStateHeader, publish_ns) == 24, "EncircleStateHeader.publish_ns: offset");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleStateHeader, ideal_ns) == 32, "EncircleStateHeader.ideal_ns: offset");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleStateHeader, n) == 40, "EncircleStateHeader.n: offset");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleStateHeader, run_flags) == 44, "EncircleStateHeader.run_flags: offset");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleStateHeader, target) == 48, "EncircleStateHeader.target: offset");

/* Setpoint: 176 bytes, aligned to 8. */
#define ENCIRCLE_SETPOINT_TYPE_NAME "encircle::msg::Setpoint::v2"
#define ENCIRCLE_SETPOINT_SIZE 176
#define ENCIRCLE_SETPOINT_ALIGN 8
typedef struct EncircleSetpoint {
    uint32_t uav;
    uint32_t kind;
    uint64_t reply_tick;
    uint64_t seq;
    uint64_t tick;
    uint64_t mpc_tick;
    uint64_t state_publish_ns;
    uint64_t release_ns;
    uint64_t finish_ns;
    uint64_t publish_ns;
    uint64_t solve_ns;
    uint32_t status;
    uint32_t iterations;
    double cmd[2];
    double v[2];
    double phi_di;
    double input[4];
    uint32_t lead;
    uint32_t lag;
    uint32_t absent;
    uint32_t flags;
} EncircleSetpoint;
ENCIRCLE_STATIC_ASSERT(sizeof(EncircleSetpoint) == 176, "EncircleSetpoint: size");
ENCIRCLE_STATIC_ASSERT(ENCIRCLE_ALIGNOF(EncircleSetpoint) == 8, "EncircleSetpoint: alignment");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleSetpoint, uav) == 0, "EncircleSetpoint.uav: offset");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleSetpoint, kind) == 4, "EncircleSetpoint.kind: offset");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleSetpoint, reply_tick) == 8, "EncircleSetpoint.reply_tick: offset");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleSetpoint, seq) == 16, "EncircleSetpoint.seq: offset");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleSetpoint, tick) == 24, "EncircleSetpoint.tick: offset");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleSetpoint, mpc_tick) == 32, "EncircleSetpoint.mpc_tick: offset");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleSetpoint, state_publish_ns) == 40, "EncircleSetpoint.state_publish_ns: offset");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleSetpoint, release_ns) == 48, "EncircleSetpoint.release_ns: offset");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleSetpoint, finish_ns) == 56, "EncircleSetpoint.finish_ns: offset");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleSetpoint, publish_ns) == 64, "EncircleSetpoint.publish_ns: offset");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleSetpoint, solve_ns) == 72, "EncircleSetpoint.solve_ns: offset");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleSetpoint, status) == 80, "EncircleSetpoint.status: offset");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleSetpoint, iterations) == 84, "EncircleSetpoint.iterations: offset");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleSetpoint, cmd) == 88, "EncircleSetpoint.cmd: offset");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleSetpoint, v) == 104, "EncircleSetpoint.v: offset");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleSetpoint, phi_di) == 120, "EncircleSetpoint.phi_di: offset");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleSetpoint, input) == 128, "EncircleSetpoint.input: offset");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleSetpoint, lead) == 160, "EncircleSetpoint.lead: offset");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleSetpoint, lag) == 164, "EncircleSetpoint.lag: offset");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleSetpoint, absent) == 168, "EncircleSetpoint.absent: offset");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleSetpoint, flags) == 172, "EncircleSetpoint.flags: offset");

/* FaultCommand: 80 bytes, aligned to 8. */
#define ENCIRCLE_FAULT_COMMAND_TYPE_NAME "encircle::msg::FaultCommand::v2"
#define ENCIRCLE_FAULT_COMMAND_SIZE 80
#define ENCIRCLE_FAULT_COMMAND_ALIGN 8
typedef struct EncircleFaultCommand {
    uint32_t kind;
    uint32_t uav;
    uint64_t at_ns;
    uint64_t duration_ns;
    uint64_t seed;
    double params[4];
    uint32_t source;
    uint32_t _reserved;
    uint64_t sent_ns;
} EncircleFaultCommand;
ENCIRCLE_STATIC_ASSERT(sizeof(EncircleFaultCommand) == 80, "EncircleFaultCommand: size");
ENCIRCLE_STATIC_ASSERT(ENCIRCLE_ALIGNOF(EncircleFaultCommand) == 8, "EncircleFaultCommand: alignment");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleFaultCommand, kind) == 0, "EncircleFaultCommand.kind: offset");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleFaultCommand, uav) == 4, "EncircleFaultCommand.uav: offset");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleFaultCommand, at_ns) == 8, "EncircleFaultCommand.at_ns: offset");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleFaultCommand, duration_ns) == 16, "EncircleFaultCommand.duration_ns: offset");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleFaultCommand, seed) == 24, "EncircleFaultCommand.seed: offset");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleFaultCommand, params) == 32, "EncircleFaultCommand.params: offset");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleFaultCommand, source) == 64, "EncircleFaultCommand.source: offset");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleFaultCommand, _reserved) == 68, "EncircleFaultCommand._reserved: offset");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleFaultCommand, sent_ns) == 72, "EncircleFaultCommand.sent_ns: offset");

/* LifecycleEvent: 48 bytes, aligned to 8. */
#define ENCIRCLE_LIFECYCLE_EVENT_TYPE_NAME "encircle::msg::LifecycleEvent::v1"
#define ENCIRCLE_LIFECYCLE_EVENT_SIZE 48
#define ENCIRCLE_LIFECYCLE_EVENT_ALIGN 8
typedef struct EncircleLifecycleEvent {
    uint32_t kind;
    uint32_t uav;
    uint32_t pid;
    uint32_t signal;
    int32_t exit_code;
    uint32_t far_agents;
    uint64_t at_ns;
    uint64_t duration_ns;
    uint64_t sent_ns;
} EncircleLifecycleEvent;
ENCIRCLE_STATIC_ASSERT(sizeof(EncircleLifecycleEvent) == 48, "EncircleLifecycleEvent: size");
ENCIRCLE_STATIC_ASSERT(ENCIRCLE_ALIGNOF(EncircleLifecycleEvent) == 8, "EncircleLifecycleEvent: alignment");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleLifecycleEvent, kind) == 0, "EncircleLifecycleEvent.kind: offset");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleLifecycleEvent, uav) == 4, "EncircleLifecycleEvent.uav: offset");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleLifecycleEvent, pid) == 8, "EncircleLifecycleEvent.pid: offset");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleLifecycleEvent, signal) == 12, "EncircleLifecycleEvent.signal: offset");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleLifecycleEvent, exit_code) == 16, "EncircleLifecycleEvent.exit_code: offset");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleLifecycleEvent, far_agents) == 20, "EncircleLifecycleEvent.far_agents: offset");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleLifecycleEvent, at_ns) == 24, "EncircleLifecycleEvent.at_ns: offset");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleLifecycleEvent, duration_ns) == 32, "EncircleLifecycleEvent.duration_ns: offset");
ENCIRCLE_STATIC_ASSERT(offsetof(EncircleLifecycleEvent, sent_ns) == 40, "EncircleLifecycleEvent.sent_ns: offset");

#endif /* ENCIRCLE_H */
