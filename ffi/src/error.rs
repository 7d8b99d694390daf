//! The library's errors: a status per call and, for the calling thread, the message of the last
//! failure. No panic crosses the ABI: every entry runs under [`guard`].

use std::cell::RefCell;
use std::ffi::{c_char, CString};
use std::panic::{catch_unwind, AssertUnwindSafe};

/// What a call of the library did. `ENCIRCLE_OK` (0) is success; on any other status
/// `encircle_last_error()` says what differs and what to do.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EncircleStatus {
    /// Success.
    Ok = 0,
    /// A null pointer, a run id that is not one, a UAV out of range, a callback missing.
    InvalidArgument = 1,
    /// No run of that id for this user on this host (or it is another user's).
    NoRun = 2,
    /// The run's scenario cannot be read or is invalid.
    Scenario = 3,
    /// The shared-memory transport failed.
    Transport = 4,
    /// Another live process of the run holds the seat (a second plant, or a second agent of
    /// the UAV).
    Taken = 5,
    /// Not every expected subscriber connected within `timing.startup_timeout`.
    StartupTimeout = 6,
    /// No state came within the timeout.
    Timeout = 7,
    /// The run is over: the plant published its END sample (or it was already over).
    Ended = 8,
    /// The call is not valid now (a setpoint before any state, a second answer to one state).
    Sequence = 9,
    /// A bug of the library: it was caught at the ABI; the handle must not be used again except
    /// to close it.
    Panic = 10,
}

thread_local! {
    static LAST: RefCell<CString> = RefCell::new(CString::default());
}

/// Records `message` as this thread's last error and returns `status`.
pub fn fail(status: EncircleStatus, message: impl std::fmt::Display) -> EncircleStatus {
    let text = message.to_string().replace('\0', " ");
    LAST.with(|l| *l.borrow_mut() = CString::new(text).unwrap_or_default());
    status
}

/// Hands the handle of an `open` out through `out` (checked non-null and writable by the caller
/// of this), or returns the failure's status.
///
/// # Safety
/// `out` is non-null and writable.
pub unsafe fn hand_out<T>(out: *mut *mut T, opened: Result<T, EncircleStatus>) -> EncircleStatus {
    match opened {
        // SAFETY: `out` is non-null and writable (this function's contract).
        Ok(h) => unsafe {
            *out = Box::into_raw(Box::new(h));
            EncircleStatus::Ok
        },
        Err(e) => e,
    }
}

/// Runs `f`, turning a panic into [`EncircleStatus::Panic`] with its message. A handle that `f`
/// was using may be left half-updated (hence `AssertUnwindSafe`): the header says that after
/// `ENCIRCLE_PANIC` a handle may only be closed, and closing only drops it.
pub fn guard(f: impl FnOnce() -> EncircleStatus) -> EncircleStatus {
    catch_unwind(AssertUnwindSafe(f)).unwrap_or_else(|p| {
        let what = (p.downcast_ref::<&str>().map(|s| s.to_string()))
            .or_else(|| p.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "a panic".into());
        fail(
            EncircleStatus::Panic,
            format!("libencircle: internal error ({what}): please report it; close the handle"),
        )
    })
}

/// The message of the calling thread's last failed call (empty if none failed). The pointer is
/// valid until the next call of the library on this thread; copy the text to keep it.
#[no_mangle]
pub extern "C" fn encircle_last_error() -> *const c_char {
    LAST.with(|l| l.borrow().as_ptr())
}

/// The name of a status, a static string (never freed).
#[no_mangle]
pub extern "C" fn encircle_status_name(status: EncircleStatus) -> *const c_char {
    let s: &'static [u8] = match status {
        EncircleStatus::Ok => b"ok\0",
        EncircleStatus::InvalidArgument => b"invalid argument\0",
        EncircleStatus::NoRun => b"no run\0",
        EncircleStatus::Scenario => b"scenario\0",
        EncircleStatus::Transport => b"transport\0",
        EncircleStatus::Taken => b"taken\0",
        EncircleStatus::StartupTimeout => b"startup timeout\0",
        EncircleStatus::Timeout => b"timeout\0",
        EncircleStatus::Ended => b"ended\0",
        EncircleStatus::Sequence => b"sequence\0",
        EncircleStatus::Panic => b"panic\0",
    };
    s.as_ptr().cast()
}

/// A transport error as a status and its message.
pub fn transport(e: &encircle_runtime::service::TransportError) -> EncircleStatus {
    use encircle_runtime::service::TransportError as T;
    let status = match e {
        T::Taken { .. } => EncircleStatus::Taken,
        T::InvalidRunId(_) => EncircleStatus::InvalidArgument,
        T::NoRun(_) => EncircleStatus::NoRun,
        _ => EncircleStatus::Transport,
    };
    fail(status, e)
}
