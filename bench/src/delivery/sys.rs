//! Clocks and sockets, through libc: thread CPU time, rusage, and `SOCK_SEQPACKET` Unix sockets.

use super::Packet;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::os::unix::ffi::OsStrExt;
use std::path::Path;

fn timespec_ns(ts: &libc::timespec) -> u64 {
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// CPU time of the calling thread, ns.
pub(super) fn thread_cpu_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; this clock always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    timespec_ns(&ts)
}

fn rusage(who: libc::c_int) -> libc::rusage {
    // SAFETY: all-zero bytes are a valid rusage (integers only).
    let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: `ru` is a valid, writable rusage.
    unsafe { libc::getrusage(who, &mut ru) };
    ru
}

/// User + system CPU of this process, ns.
pub(super) fn rusage_ns() -> u64 {
    let ru = rusage(libc::RUSAGE_SELF);
    let tv = |t: libc::timeval| t.tv_sec as u64 * 1_000_000_000 + t.tv_usec as u64 * 1000;
    tv(ru.ru_utime) + tv(ru.ru_stime)
}

/// Minor page faults of the calling thread so far.
pub(super) fn minor_faults() -> u64 {
    rusage(libc::RUSAGE_THREAD).ru_minflt as u64
}

fn os_error(what: &str) -> String {
    format!("{what}: {}", std::io::Error::last_os_error())
}

fn seqpacket_socket() -> Result<OwnedFd, String> {
    // SAFETY: plain socket(2); the descriptor is checked, then owned.
    let fd = unsafe { libc::socket(libc::AF_UNIX, libc::SOCK_SEQPACKET | libc::SOCK_CLOEXEC, 0) };
    if fd < 0 {
        return Err(os_error("socket(AF_UNIX, SOCK_SEQPACKET)"));
    }
    // SAFETY: `fd` is a fresh descriptor that nothing else owns.
    Ok(unsafe { OwnedFd::from_raw_fd(fd) })
}

fn socket_address(path: &Path) -> Result<libc::sockaddr_un, String> {
    let mut addr = libc::sockaddr_un {
        sun_family: libc::AF_UNIX as libc::sa_family_t,
        sun_path: [0; 108],
    };
    let bytes = path.as_os_str().as_bytes();
    if bytes.len() >= addr.sun_path.len() {
        return Err(format!("socket path too long: {}", path.display()));
    }
    for (d, s) in addr.sun_path.iter_mut().zip(bytes) {
        *d = *s as libc::c_char;
    }
    Ok(addr)
}

fn set_option<T>(fd: &OwnedFd, name: libc::c_int, value: &T) -> Result<(), String> {
    // SAFETY: `value` points to a live T of the given size, as the option expects.
    let rc = unsafe {
        libc::setsockopt(
            fd.as_raw_fd(),
            libc::SOL_SOCKET,
            name,
            (value as *const T).cast(),
            std::mem::size_of::<T>() as libc::socklen_t,
        )
    };
    if rc != 0 {
        return Err(os_error("setsockopt"));
    }
    Ok(())
}

const SECOND: libc::timeval = libc::timeval {
    tv_sec: 1,
    tv_usec: 0,
};

pub(super) fn uds_listen(path: &Path) -> Result<OwnedFd, String> {
    let fd = seqpacket_socket()?;
    let addr = socket_address(path)?;
    let len = std::mem::size_of::<libc::sockaddr_un>() as libc::socklen_t;
    // SAFETY: `addr` is a valid sockaddr_un of `len` bytes.
    let rc = unsafe {
        libc::bind(
            fd.as_raw_fd(),
            (&addr as *const libc::sockaddr_un).cast(),
            len,
        )
    };
    if rc != 0 {
        return Err(os_error(&format!("bind {}", path.display())));
    }
    // SAFETY: `fd` is a bound socket.
    if unsafe { libc::listen(fd.as_raw_fd(), 64) } != 0 {
        return Err(os_error("listen"));
    }
    Ok(fd)
}

/// One pending connection, or `None` after 50 ms without one. The plant's side of it gets a
/// send buffer for a few whole samples, and a send time-out.
pub(super) fn uds_accept(listener: &OwnedFd) -> Result<Option<OwnedFd>, String> {
    let mut pfd = libc::pollfd {
        fd: listener.as_raw_fd(),
        events: libc::POLLIN,
        revents: 0,
    };
    // SAFETY: `pfd` is one valid pollfd.
    if unsafe { libc::poll(&mut pfd, 1, 50) } <= 0 {
        return Ok(None);
    }
    // SAFETY: accept4 on a listening socket; null address arguments are allowed.
    let fd = unsafe {
        libc::accept4(
            listener.as_raw_fd(),
            std::ptr::null_mut(),
            std::ptr::null_mut(),
            libc::SOCK_CLOEXEC,
        )
    };
    if fd < 0 {
        return Err(os_error("accept"));
    }
    // SAFETY: `fd` is a fresh descriptor that nothing else owns.
    let fd = unsafe { OwnedFd::from_raw_fd(fd) };
    let sndbuf = (4 * std::mem::size_of::<Packet>()) as libc::c_int;
    set_option(&fd, libc::SO_SNDBUF, &sndbuf)?;
    set_option(&fd, libc::SO_SNDTIMEO, &SECOND)?;
    Ok(Some(fd))
}

pub(super) fn uds_connect(path: &Path) -> Result<OwnedFd, String> {
    let fd = seqpacket_socket()?;
    let addr = socket_address(path)?;
    let len = std::mem::size_of::<libc::sockaddr_un>() as libc::socklen_t;
    // SAFETY: `addr` is a valid sockaddr_un of `len` bytes.
    let rc = unsafe {
        libc::connect(
            fd.as_raw_fd(),
            (&addr as *const libc::sockaddr_un).cast(),
            len,
        )
    };
    if rc != 0 {
        return Err(os_error(&format!("connect {}", path.display())));
    }
    set_option(&fd, libc::SO_RCVTIMEO, &SECOND)?;
    Ok(fd)
}

/// Sends the first `len` bytes of `s` as one packet; `false` if the socket was full.
pub(super) fn send_packet(
    fd: &OwnedFd,
    s: &Packet,
    len: usize,
    flags: libc::c_int,
) -> Result<bool, String> {
    debug_assert!(len <= std::mem::size_of::<Packet>());
    // SAFETY: `s` is a live, fully initialised #[repr(C)] value without padding, of at least
    // `len` bytes.
    let sent = unsafe {
        libc::send(
            fd.as_raw_fd(),
            (s as *const Packet).cast(),
            len,
            flags | libc::MSG_NOSIGNAL,
        )
    };
    if sent == len as isize {
        return Ok(true);
    }
    let e = std::io::Error::last_os_error();
    if sent < 0 && e.kind() == std::io::ErrorKind::WouldBlock {
        return Ok(false);
    }
    Err(format!("send to a reader: {e}"))
}

pub(super) enum Received {
    Packet(usize),
    TimedOut,
    Interrupted,
    Closed,
}

/// Blocks (up to the socket's time-out) for one packet, written into `buf`.
pub(super) fn recv_packet(fd: &OwnedFd, buf: &mut Packet) -> Result<Received, String> {
    // SAFETY: `buf` is a valid, writable Packet of the given size, and any bytes make a valid
    // Packet (integers and floats only).
    let got = unsafe {
        libc::recv(
            fd.as_raw_fd(),
            (buf as *mut Packet).cast(),
            std::mem::size_of::<Packet>(),
            0,
        )
    };
    if got > 0 {
        return Ok(Received::Packet(got as usize));
    }
    if got == 0 {
        return Ok(Received::Closed);
    }
    let e = std::io::Error::last_os_error();
    match e.kind() {
        std::io::ErrorKind::WouldBlock => Ok(Received::TimedOut),
        std::io::ErrorKind::Interrupted => Ok(Received::Interrupted),
        _ => Err(format!("recv: {e}")),
    }
}

/// Sets the calling thread's timer slack, ns: how late the kernel may end its sleeps.
pub(super) fn set_timer_slack_ns(ns: u64) {
    // SAFETY: PR_SET_TIMERSLACK takes a plain integer and affects only the calling thread.
    unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, ns as libc::c_ulong, 0, 0, 0) };
}
