//! systemd's notify protocol (`Type=notify`): `READY=1` once a stage is set up,
//! `WATCHDOG=1` at half the unit's `WatchdogSec`, `STOPPING=1` when it drains, sent as
//! datagrams to `$NOTIFY_SOCKET` (a path, or an abstract name starting with `@`).
//! Outside systemd (no `$NOTIFY_SOCKET`) every call does nothing.

use std::os::unix::net::{SocketAddr, UnixDatagram};
use std::time::{Duration, Instant};

/// The notify socket of this process, if systemd gave one.
#[derive(Debug)]
pub struct Notifier {
    socket: Option<(UnixDatagram, SocketAddr)>,
    watchdog: Option<Duration>,
    last_ping: Instant,
}

fn address(spec: &str) -> std::io::Result<SocketAddr> {
    match spec.strip_prefix('@') {
        Some(name) => {
            use std::os::linux::net::SocketAddrExt;
            SocketAddr::from_abstract_name(name.as_bytes())
        }
        None => SocketAddr::from_pathname(spec),
    }
}

impl Notifier {
    /// From `$NOTIFY_SOCKET` and `$WATCHDOG_USEC`; a socket that cannot be opened is
    /// logged once and ignored.
    pub fn from_env() -> Self {
        let socket = std::env::var("NOTIFY_SOCKET").ok().and_then(|spec| {
            match UnixDatagram::unbound().and_then(|s| Ok((s, address(&spec)?))) {
                Ok(pair) => Some(pair),
                Err(e) => {
                    tracing::warn!("notify: cannot use NOTIFY_SOCKET {spec}: {e}");
                    None
                }
            }
        });
        let watchdog = std::env::var("WATCHDOG_USEC")
            .ok()
            .and_then(|v| v.parse::<u64>().ok())
            .filter(|&us| us > 0)
            .map(|us| Duration::from_micros(us / 2));
        Self {
            socket,
            watchdog,
            last_ping: Instant::now(),
        }
    }

    /// Whether systemd listens.
    pub fn active(&self) -> bool {
        self.socket.is_some()
    }

    fn send(&self, state: &str) {
        if let Some((socket, addr)) = &self.socket
            && let Err(e) = socket.send_to_addr(state.as_bytes(), addr)
        {
            tracing::warn!("notify: {state:?} not delivered: {e}");
        }
    }

    /// `READY=1` with a status line.
    pub fn ready(&self, status: &str) {
        self.send(&format!("READY=1\nSTATUS={status}"));
    }

    /// `WATCHDOG=1` when half the watchdog interval has passed since the last ping.
    pub fn alive(&mut self) {
        if let Some(every) = self.watchdog
            && self.last_ping.elapsed() >= every
        {
            self.send("WATCHDOG=1");
            self.last_ping = Instant::now();
        }
    }

    /// `STOPPING=1`.
    pub fn stopping(&self) {
        self.send("STOPPING=1");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ready_and_watchdog_reach_a_path_socket() {
        let dir = std::env::temp_dir().join(format!("rvipe-notify-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap_or_default();
        let path = dir.join("notify.sock");
        let _ = std::fs::remove_file(&path);
        let listener = match UnixDatagram::bind(&path) {
            Ok(l) => l,
            Err(e) => panic!("bind {}: {e}", path.display()),
        };
        let mut n = Notifier {
            socket: Some((
                UnixDatagram::unbound().unwrap_or_else(|e| panic!("{e}")),
                address(path.to_str().unwrap_or_default()).unwrap_or_else(|e| panic!("{e}")),
            )),
            watchdog: Some(Duration::ZERO),
            last_ping: Instant::now(),
        };
        n.ready("up");
        n.alive();
        let mut buf = [0u8; 64];
        let k = listener.recv(&mut buf).unwrap_or_default();
        assert_eq!(&buf[..k], b"READY=1\nSTATUS=up");
        let k = listener.recv(&mut buf).unwrap_or_default();
        assert_eq!(&buf[..k], b"WATCHDOG=1");
        assert!(address("@rvipe-abstract").is_ok());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
