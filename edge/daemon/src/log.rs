//! Logs: the project's `tracing` events written to stderr, one line each, as
//! `[   12.345] LEVEL message key=value…` (seconds since [`init`]).
//!
//! `RVIPE_LOG` sets the most verbose level written for the project's own events
//! (`error`, `warn`, `info` — the default —, `debug`, `trace`, or `off`); the libraries'
//! events (ONNX Runtime's, through `ort`) are written from `warn` up. A journal
//! (systemd) stores each line as it is. The command line's own output — results, the
//! progress line of file inputs, the one `error:` line of a failure — is not a log and
//! does not go through here.

use std::fmt::Write as _;
use std::time::Instant;
use tracing::field::{Field, Visit};
use tracing::level_filters::LevelFilter;
use tracing::span::{Attributes, Id, Record};
use tracing::{Event, Level, Metadata, Subscriber};

/// The crate-name prefix of the project's own events.
const OWN: &str = "rvipe";

/// Installs the stderr logger as the process's `tracing` subscriber, at the level
/// `RVIPE_LOG` names (see the module). An unknown level is reported once and the
/// default kept. A second call (a subscriber already set) changes nothing.
pub fn init() {
    let (level, unknown) = match std::env::var("RVIPE_LOG") {
        Ok(v) => match parse_level(&v) {
            Some(l) => (l, None),
            None => (LevelFilter::INFO, Some(v)),
        },
        Err(_) => (LevelFilter::INFO, None),
    };
    let logger = StderrLogger {
        own: level,
        start: Instant::now(),
    };
    if tracing::subscriber::set_global_default(logger).is_ok()
        && let Some(v) = unknown
    {
        tracing::warn!(
            "RVIPE_LOG={v:?} is not a level (error, warn, info, debug, trace, off): info"
        );
    }
}

/// The level a `RVIPE_LOG` value names.
pub fn parse_level(value: &str) -> Option<LevelFilter> {
    Some(match value.trim().to_ascii_lowercase().as_str() {
        "off" => LevelFilter::OFF,
        "error" => LevelFilter::ERROR,
        "warn" | "warning" => LevelFilter::WARN,
        "info" => LevelFilter::INFO,
        "debug" => LevelFilter::DEBUG,
        "trace" => LevelFilter::TRACE,
        _ => return None,
    })
}

/// Writes events to stderr; spans are not tracked (none is opened here).
struct StderrLogger {
    /// Most verbose level of the project's own events.
    own: LevelFilter,
    start: Instant,
}

impl StderrLogger {
    fn limit(&self, target: &str) -> LevelFilter {
        if target.starts_with(OWN) {
            self.own
        } else {
            self.own.min(LevelFilter::WARN)
        }
    }
}

impl Subscriber for StderrLogger {
    fn enabled(&self, metadata: &Metadata<'_>) -> bool {
        *metadata.level() <= self.limit(metadata.target())
    }

    fn max_level_hint(&self) -> Option<LevelFilter> {
        // The libraries' limit is never above the project's.
        Some(self.own)
    }

    fn new_span(&self, _: &Attributes<'_>) -> Id {
        Id::from_u64(1)
    }

    fn record(&self, _: &Id, _: &Record<'_>) {}

    fn record_follows_from(&self, _: &Id, _: &Id) {}

    fn event(&self, event: &Event<'_>) {
        let line = format_line(
            self.start.elapsed().as_secs_f64(),
            event.metadata().level(),
            event,
        );
        eprintln!("{line}");
    }

    fn enter(&self, _: &Id) {}

    fn exit(&self, _: &Id) {}
}

/// One log line: time, level, the message, then the other fields as `key=value`.
fn format_line(seconds: f64, level: &Level, event: &Event<'_>) -> String {
    let mut fields = Fields::default();
    event.record(&mut fields);
    format!(
        "[{seconds:>9.3}] {:<5} {}{}",
        level.as_str(),
        fields.message,
        fields.rest
    )
}

/// An event's fields: the message, and the others as ` key=value`.
#[derive(Default)]
struct Fields {
    message: String,
    rest: String,
}

impl Visit for Fields {
    fn record_debug(&mut self, field: &Field, value: &dyn std::fmt::Debug) {
        if field.name() == "message" {
            let _ = write!(self.message, "{value:?}");
        } else {
            let _ = write!(self.rest, " {}={value:?}", field.name());
        }
    }

    fn record_str(&mut self, field: &Field, value: &str) {
        if field.name() == "message" {
            self.message.push_str(value);
        } else {
            let _ = write!(self.rest, " {}={value}", field.name());
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use std::sync::{Arc, Mutex};

    /// Formats every event into `lines` instead of stderr.
    struct Capture {
        inner: StderrLogger,
        lines: Arc<Mutex<Vec<String>>>,
    }

    impl Subscriber for Capture {
        fn enabled(&self, m: &Metadata<'_>) -> bool {
            self.inner.enabled(m)
        }
        fn new_span(&self, a: &Attributes<'_>) -> Id {
            self.inner.new_span(a)
        }
        fn record(&self, _: &Id, _: &Record<'_>) {}
        fn record_follows_from(&self, _: &Id, _: &Id) {}
        fn event(&self, e: &Event<'_>) {
            let line = format_line(1.5, e.metadata().level(), e);
            self.lines.lock().unwrap().push(line);
        }
        fn enter(&self, _: &Id) {}
        fn exit(&self, _: &Id) {}
    }

    #[test]
    fn levels_filter_and_lines_carry_the_message_and_fields() {
        let lines = Arc::new(Mutex::new(Vec::new()));
        let capture = Capture {
            inner: StderrLogger {
                own: LevelFilter::INFO,
                start: Instant::now(),
            },
            lines: lines.clone(),
        };
        tracing::subscriber::with_default(capture, || {
            tracing::info!(frames = 3, "capture: {} frames", 3);
            tracing::debug!("capture: not written at info");
            tracing::warn!(target: "ort", "a library's warning");
            tracing::info!(target: "ort", "a library's info: not written");
        });
        let lines = lines.lock().unwrap();
        assert_eq!(
            *lines,
            vec![
                "[    1.500] INFO  capture: 3 frames frames=3".to_string(),
                "[    1.500] WARN  a library's warning".to_string(),
            ]
        );
    }

    #[test]
    fn log_levels_parse() {
        assert_eq!(parse_level("Debug"), Some(LevelFilter::DEBUG));
        assert_eq!(parse_level(" off "), Some(LevelFilter::OFF));
        assert_eq!(parse_level("loud"), None);
    }
}
