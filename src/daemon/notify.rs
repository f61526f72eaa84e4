//! Telling systemd how the service is doing: the `sd_notify` datagram protocol (`READY=1`,
//! `STATUS=`, `WATCHDOG=1`, `STOPPING=1`) and the watchdog interval systemd asks for.
//!
//! The protocol is one `AF_UNIX` datagram of `KEY=VALUE` lines to the socket named by
//! `NOTIFY_SOCKET` (a path, or an abstract name written with a leading `@`), so it is done
//! here by hand with the standard library instead of a dependency. Outside systemd the
//! variable is unset and every call is a no-op, so callers never need to ask.
//!
//! `WATCHDOG=1` must only be sent from the place where results are actually produced: a
//! stalled camera or a dead worker has to stop the pings so that systemd restarts the
//! service. [`Notifier::watchdog`] may be called once per result; it rate-limits itself.

use std::ffi::OsStr;
use std::os::linux::net::SocketAddrExt;
use std::os::unix::ffi::OsStrExt;
use std::os::unix::net::{SocketAddr, UnixDatagram};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Pings per watchdog interval. systemd's documentation asks for at least two; four leaves a
/// margin for a slow frame or a scheduling hiccup without flooding the manager.
const PINGS_PER_INTERVAL: u32 = 4;

/// No ping sent yet.
const NEVER: u64 = u64::MAX;

/// A handle on the service manager's notification socket. Cheap to clone; every clone sends
/// to the same socket and shares the watchdog rate limit, so pipeline threads can each hold
/// one.
#[derive(Debug, Clone, Default)]
pub struct Notifier {
    inner: Option<Arc<Inner>>,
}

#[derive(Debug)]
struct Inner {
    socket: UnixDatagram,
    addr: SocketAddr,
    watchdog: Option<Duration>,
    started: Instant,
    /// Microseconds after `started` of the last `WATCHDOG=1` sent, or [`NEVER`].
    last_ping_us: AtomicU64,
    /// A failed send is logged once: systemd going away must not fill the log per frame.
    warned: AtomicBool,
}

impl Notifier {
    /// The notifier systemd set up through `NOTIFY_SOCKET`, `WATCHDOG_USEC` and
    /// `WATCHDOG_PID`, or a silent one when the service was not started by systemd.
    ///
    /// A malformed variable is an error naming it and its value: under `Type=notify` a
    /// notifier that silently sends nothing would only show as a start timeout much later.
    pub fn from_env() -> anyhow::Result<Notifier> {
        Notifier::from_vars(
            std::env::var_os("NOTIFY_SOCKET").as_deref(),
            std::env::var_os("WATCHDOG_USEC").as_deref(),
            std::env::var_os("WATCHDOG_PID").as_deref(),
        )
    }

    /// [`Notifier::from_env`] with the three variables given, for tests and for callers that
    /// read the environment once.
    pub fn from_vars(
        notify_socket: Option<&OsStr>,
        watchdog_usec: Option<&OsStr>,
        watchdog_pid: Option<&OsStr>,
    ) -> anyhow::Result<Notifier> {
        let Some(name) = notify_socket.filter(|s| !s.is_empty()) else {
            return Ok(Notifier::default());
        };
        let addr = socket_addr(name)?;
        let watchdog = watchdog_interval(watchdog_usec, watchdog_pid)?;
        let socket = UnixDatagram::unbound().map_err(|e| {
            anyhow::anyhow!("NOTIFY_SOCKET: cannot create a Unix datagram socket: {e}")
        })?;
        Ok(Notifier {
            inner: Some(Arc::new(Inner {
                socket,
                addr,
                watchdog,
                started: Instant::now(),
                last_ping_us: AtomicU64::new(NEVER),
                warned: AtomicBool::new(false),
            })),
        })
    }

    /// Whether a service manager is listening.
    pub fn is_enabled(&self) -> bool {
        self.inner.is_some()
    }

    /// The interval systemd expects pings within (`WatchdogSec=`), when it set one for this
    /// process. [`Notifier::watchdog`] already paces itself to a quarter of it.
    pub fn watchdog_interval(&self) -> Option<Duration> {
        self.inner.as_ref().and_then(|inner| inner.watchdog)
    }

    /// Start-up is complete: the source is open and the serial port is set up.
    pub fn ready(&self) {
        self.send("READY=1");
    }

    /// A one-line status for `systemctl status` (fps, drops, link state). Line breaks would
    /// end the `STATUS=` assignment early, so they become spaces.
    pub fn status(&self, text: &str) {
        if self.inner.is_some() {
            self.send(&format!("STATUS={}", text.replace(['\n', '\r'], " ")));
        }
    }

    /// Proof of life: call it where a result has just been produced. Sends `WATCHDOG=1` when
    /// systemd asked for a watchdog and a quarter interval has passed since the last ping.
    pub fn watchdog(&self) {
        let Some(inner) = &self.inner else { return };
        let Some(interval) = inner.watchdog else {
            return;
        };
        let now_us = inner.started.elapsed().as_micros() as u64;
        let spacing_us = (interval / PINGS_PER_INTERVAL).as_micros() as u64;
        let last = inner.last_ping_us.load(Ordering::Relaxed);
        if last != NEVER && now_us.saturating_sub(last) < spacing_us {
            return;
        }
        // Only the thread that wins the exchange pings, so workers finishing together send
        // one datagram, not one each.
        if inner
            .last_ping_us
            .compare_exchange(last, now_us, Ordering::Relaxed, Ordering::Relaxed)
            .is_ok()
        {
            self.send("WATCHDOG=1");
        }
    }

    /// Shutdown has begun; systemd shows the unit as deactivating.
    pub fn stopping(&self) {
        self.send("STOPPING=1");
    }

    fn send(&self, message: &str) {
        let Some(inner) = &self.inner else { return };
        if let Err(e) = inner.socket.send_to_addr(message.as_bytes(), &inner.addr) {
            if !inner.warned.swap(true, Ordering::Relaxed) {
                log::warn!(
                    "cannot notify systemd ({message}): {e}; further failures are not logged"
                );
            }
        }
    }
}

/// `NOTIFY_SOCKET` as a socket address: an absolute path, or `@name` for the abstract
/// namespace (the `@` stands for the leading NUL byte).
fn socket_addr(name: &OsStr) -> anyhow::Result<SocketAddr> {
    let bytes = name.as_bytes();
    let addr = match bytes.first() {
        Some(b'@') => SocketAddr::from_abstract_name(&bytes[1..]),
        Some(b'/') => SocketAddr::from_pathname(name),
        _ => {
            return Err(crate::input_error(format!(
                "NOTIFY_SOCKET: `{}` is neither an absolute path nor an @abstract name",
                name.to_string_lossy()
            )))
        }
    };
    addr.map_err(|e| {
        crate::input_error(format!(
            "NOTIFY_SOCKET: `{}` is not a usable socket address: {e}",
            name.to_string_lossy()
        ))
    })
}

/// The watchdog interval from `WATCHDOG_USEC`, unless `WATCHDOG_PID` names another process
/// (systemd sets it so that a forked child does not ping on its parent's behalf).
fn watchdog_interval(
    usec: Option<&OsStr>,
    pid: Option<&OsStr>,
) -> anyhow::Result<Option<Duration>> {
    let Some(usec) = usec.filter(|s| !s.is_empty()) else {
        return Ok(None);
    };
    if let Some(pid) = pid.filter(|s| !s.is_empty()) {
        let pid: u32 = parse_number("WATCHDOG_PID", pid)?;
        if pid != std::process::id() {
            return Ok(None);
        }
    }
    match parse_number("WATCHDOG_USEC", usec)? {
        0 => Ok(None),
        us => Ok(Some(Duration::from_micros(us))),
    }
}

fn parse_number<T: std::str::FromStr>(var: &str, value: &OsStr) -> anyhow::Result<T> {
    value.to_str().and_then(|s| s.parse().ok()).ok_or_else(|| {
        crate::input_error(format!(
            "{var}: `{}` is not a number",
            value.to_string_lossy()
        ))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A socket standing in for systemd's, with a short timeout so a missing message fails
    /// the test instead of hanging it.
    fn listener(addr: &SocketAddr) -> UnixDatagram {
        let socket = UnixDatagram::bind_addr(addr).unwrap();
        socket
            .set_read_timeout(Some(Duration::from_secs(2)))
            .unwrap();
        socket
    }

    fn receive(socket: &UnixDatagram) -> String {
        let mut buf = [0u8; 4096];
        let n = socket.recv(&mut buf).unwrap();
        String::from_utf8(buf[..n].to_vec()).unwrap()
    }

    fn nothing_waiting(socket: &UnixDatagram) -> bool {
        socket.set_nonblocking(true).unwrap();
        let mut buf = [0u8; 64];
        let empty =
            matches!(socket.recv(&mut buf), Err(e) if e.kind() == std::io::ErrorKind::WouldBlock);
        socket.set_nonblocking(false).unwrap();
        empty
    }

    fn os(s: &str) -> Option<&OsStr> {
        Some(OsStr::new(s))
    }

    #[test]
    fn sends_each_message_to_a_path_socket() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("notify");
        let systemd = listener(&SocketAddr::from_pathname(&path).unwrap());
        let notifier = Notifier::from_vars(Some(path.as_os_str()), None, None).unwrap();
        assert!(notifier.is_enabled());

        notifier.ready();
        assert_eq!(receive(&systemd), "READY=1");
        notifier.status("29.9 fps, 0 dropped,\nlink up");
        assert_eq!(receive(&systemd), "STATUS=29.9 fps, 0 dropped, link up");
        notifier.stopping();
        assert_eq!(receive(&systemd), "STOPPING=1");
    }

    #[test]
    fn sends_to_an_abstract_socket() {
        let name = format!("honeycombd-test-{}", std::process::id());
        let systemd = listener(&SocketAddr::from_abstract_name(name.as_bytes()).unwrap());
        let notifier = Notifier::from_vars(os(&format!("@{name}")), None, None).unwrap();
        notifier.ready();
        assert_eq!(receive(&systemd), "READY=1");
    }

    #[test]
    fn watchdog_pings_are_paced_to_a_quarter_interval() {
        let name = format!("honeycombd-test-wd-{}", std::process::id());
        let systemd = listener(&SocketAddr::from_abstract_name(name.as_bytes()).unwrap());
        let notifier = Notifier::from_vars(os(&format!("@{name}")), os("1000000"), None).unwrap();
        assert_eq!(notifier.watchdog_interval(), Some(Duration::from_secs(1)));

        // A burst of results, as many workers produce them, pings once.
        let clone = notifier.clone();
        for _ in 0..100 {
            clone.watchdog();
            notifier.watchdog();
        }
        assert_eq!(receive(&systemd), "WATCHDOG=1");
        assert!(nothing_waiting(&systemd));

        // After a quarter interval the next result pings again.
        std::thread::sleep(Duration::from_millis(300));
        notifier.watchdog();
        assert_eq!(receive(&systemd), "WATCHDOG=1");
    }

    #[test]
    fn no_watchdog_pings_unless_systemd_asked_for_them() {
        let name = format!("honeycombd-test-nowd-{}", std::process::id());
        let systemd = listener(&SocketAddr::from_abstract_name(name.as_bytes()).unwrap());
        let notifier = Notifier::from_vars(os(&format!("@{name}")), None, None).unwrap();
        assert_eq!(notifier.watchdog_interval(), None);
        notifier.watchdog();
        notifier.ready();
        // The first datagram to arrive is READY: the watchdog call sent nothing.
        assert_eq!(receive(&systemd), "READY=1");
    }

    #[test]
    fn watchdog_meant_for_another_process_is_ignored() {
        let other_pid = (std::process::id() + 1).to_string();
        let mine = std::process::id().to_string();
        let for_other = Notifier::from_vars(os("@x"), os("1000000"), os(&other_pid)).unwrap();
        assert_eq!(for_other.watchdog_interval(), None);
        let for_me = Notifier::from_vars(os("@x"), os("1000000"), os(&mine)).unwrap();
        assert_eq!(for_me.watchdog_interval(), Some(Duration::from_secs(1)));
    }

    #[test]
    fn without_notify_socket_everything_is_a_no_op() {
        let notifier = Notifier::from_vars(None, os("1000000"), None).unwrap();
        assert!(!notifier.is_enabled());
        assert_eq!(notifier.watchdog_interval(), None);
        notifier.ready();
        notifier.status("x");
        notifier.watchdog();
        notifier.stopping();
    }

    #[test]
    fn malformed_variables_are_named_in_the_error() {
        let err = Notifier::from_vars(os("relative/path"), None, None).unwrap_err();
        assert!(err.to_string().contains("NOTIFY_SOCKET"), "{err}");
        assert!(err.to_string().contains("relative/path"), "{err}");
        let err = Notifier::from_vars(os("@x"), os("ten seconds"), None).unwrap_err();
        assert!(err.to_string().contains("WATCHDOG_USEC"), "{err}");
        assert!(err.to_string().contains("ten seconds"), "{err}");
        let err = Notifier::from_vars(os("@x"), os("1000"), os("me")).unwrap_err();
        assert!(err.to_string().contains("WATCHDOG_PID"), "{err}");
    }

    #[test]
    fn a_vanished_socket_does_not_panic() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("gone");
        let notifier = Notifier::from_vars(Some(path.as_os_str()), None, None).unwrap();
        notifier.ready();
        notifier.ready();
    }
}
