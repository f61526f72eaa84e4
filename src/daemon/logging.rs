//! Log lines for the journal or a terminal: the `[logging]` config section and the `log`
//! crate backend the daemon and the tools install with [`init`].
//!
//! Under systemd stderr is the journal: one line per event, the level as a syslog prefix
//! (`<3>` error .. `<7>` debug, which journald turns into PRIORITY=) and no timestamp, since
//! the journal stamps every entry itself. On a terminal a person reads it: local time, a
//! level word, the module. Events that happen per frame belong at `debug` or `trace`, so the
//! default `info` level writes a handful of lines per minute, not thirty per second.

use crate::validate::Invalid;
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::io::{IsTerminal, Write as _};
use std::sync::OnceLock;

/// The `[logging]` section of the config.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LoggingConfig {
    /// The least severe level written.
    pub level: Level,
}

impl LoggingConfig {
    pub fn validate(&self) -> Result<(), Invalid> {
        // Every value serde accepts is valid.
        Ok(())
    }
}

/// Log levels as they are spelled in the config file.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Level {
    Error,
    Warn,
    #[default]
    Info,
    Debug,
    Trace,
}

impl std::str::FromStr for Level {
    type Err = String;

    fn from_str(s: &str) -> Result<Level, String> {
        match s.trim().to_ascii_lowercase().as_str() {
            "error" => Ok(Level::Error),
            "warn" | "warning" => Ok(Level::Warn),
            "info" => Ok(Level::Info),
            "debug" => Ok(Level::Debug),
            "trace" => Ok(Level::Trace),
            _ => Err(format!(
                "`{s}` is not a log level (error, warn, info, debug, trace)"
            )),
        }
    }
}

impl Level {
    fn filter(self) -> log::LevelFilter {
        match self {
            Level::Error => log::LevelFilter::Error,
            Level::Warn => log::LevelFilter::Warn,
            Level::Info => log::LevelFilter::Info,
            Level::Debug => log::LevelFilter::Debug,
            Level::Trace => log::LevelFilter::Trace,
        }
    }
}

/// How lines are written, chosen once from where stderr goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Style {
    /// `<6>pipeline: message`: for journald (or any non-terminal, which is usually a
    /// supervisor that stamps lines itself).
    Journal,
    /// `14:03:27.512 INFO  pipeline: message`: for a person at a terminal.
    Terminal,
}

impl Style {
    /// Journal style when stderr is the stream systemd connected to the journal
    /// (`JOURNAL_STREAM`) or is not a terminal at all; terminal style otherwise.
    pub fn detect() -> Style {
        let stderr = std::io::stderr();
        if journal_stream_is_stderr() || !stderr.is_terminal() {
            Style::Journal
        } else {
            Style::Terminal
        }
    }
}

/// `JOURNAL_STREAM` is `device:inode` of the journal stream. A terminal started from a user
/// session inherits the variable while its stderr is the terminal, so the variable alone is
/// not proof: stderr has to be that very stream.
fn journal_stream_is_stderr() -> bool {
    use std::os::fd::AsFd;
    use std::os::unix::fs::MetadataExt;
    let Some(value) = std::env::var_os("JOURNAL_STREAM") else {
        return false;
    };
    let Some((dev, ino)) = value.to_str().and_then(|v| v.split_once(':')) else {
        return false;
    };
    let (Ok(dev), Ok(ino)) = (dev.parse::<u64>(), ino.parse::<u64>()) else {
        return false;
    };
    let Ok(fd) = std::io::stderr().as_fd().try_clone_to_owned() else {
        return false;
    };
    match std::fs::File::from(fd).metadata() {
        Ok(meta) => meta.dev() == dev && meta.ino() == ino,
        Err(_) => false,
    }
}

struct Logger {
    style: Style,
}

static LOGGER: OnceLock<Logger> = OnceLock::new();

/// The environment variable that overrides `[logging] level` for one run, e.g.
/// `HONEYCOMBD_LOG=debug honeycombd replay ...` or `warn` to keep test output quiet.
pub const LEVEL_ENV: &str = "HONEYCOMBD_LOG";

/// Installs the logger writing to stderr at `config.level`, or at the level in
/// [`LEVEL_ENV`] when that is set. Safe to call again (a command that runs another's code
/// path): the first call picks the style, later calls only change the level.
pub fn init(config: &LoggingConfig) {
    let logger = LOGGER.get_or_init(|| Logger {
        style: Style::detect(),
    });
    // Fails only when a logger is already installed, which is the case on a second call.
    let _ = log::set_logger(logger);
    let from_env = std::env::var(LEVEL_ENV).ok().map(|v| v.parse::<Level>());
    let level = match &from_env {
        Some(Ok(level)) => *level,
        _ => config.level,
    };
    log::set_max_level(level.filter());
    if let Some(Err(reason)) = from_env {
        log::warn!("{LEVEL_ENV}: {reason}; using the config's level {level:?}");
    }
}

impl log::Log for Logger {
    fn enabled(&self, metadata: &log::Metadata) -> bool {
        metadata.level() <= log::max_level()
    }

    fn log(&self, record: &log::Record) {
        if !self.enabled(record.metadata()) {
            return;
        }
        thread_local! {
            static LINE: std::cell::RefCell<String> = const { std::cell::RefCell::new(String::new()) };
        }
        LINE.with(|line| {
            let mut line = line.borrow_mut();
            line.clear();
            let time = match self.style {
                Style::Terminal => Some(LocalTime::now()),
                Style::Journal => None,
            };
            format_line(
                &mut line,
                self.style,
                record.level(),
                record.target(),
                record.args(),
                time,
            );
            // One write per line, so lines from several threads never interleave.
            let _ = std::io::stderr().lock().write_all(line.as_bytes());
        });
    }

    fn flush(&self) {
        let _ = std::io::stderr().flush();
    }
}

/// The one line `main` writes for an error that ends the process: `honeycombd: ` and the
/// error with its whole cause chain, line breaks escaped as in [`format_line`]. In journal
/// style it carries the error priority `<3>` like the log's own error lines, so journald
/// files it as an error; at a terminal it reads like any Unix tool's error. Scripts that look
/// for it match `honeycombd: ` after an optional `<3>`.
///
/// ```
/// use honeycombd::daemon::logging::{fatal_line, Style};
/// assert_eq!(
///     fatal_line(Style::Journal, "cam.toml: camera.fps: out of range"),
///     "<3>honeycombd: cam.toml: camera.fps: out of range\n"
/// );
/// assert_eq!(fatal_line(Style::Terminal, "a\nb"), "honeycombd: a\\nb\n");
/// ```
pub fn fatal_line(style: Style, message: &str) -> String {
    let mut out = String::new();
    if style == Style::Journal {
        let _ = write!(out, "<{}>", syslog_priority(log::Level::Error));
    }
    out.push_str("honeycombd: ");
    let start = out.len();
    out.push_str(message);
    end_as_one_line(&mut out, start);
    out
}

/// Escapes the line breaks of `out[start..]` as `\n` and ends the line: one event stays one
/// journal entry with one priority.
fn end_as_one_line(out: &mut String, start: usize) {
    if out[start..].contains(['\n', '\r']) {
        let escaped = out[start..].replace('\r', "").replace('\n', "\\n");
        out.truncate(start);
        out.push_str(&escaped);
    }
    out.push('\n');
}

/// The syslog priority journald reads from a `<N>` line prefix.
pub fn syslog_priority(level: log::Level) -> u8 {
    match level {
        log::Level::Error => 3,
        log::Level::Warn => 4,
        log::Level::Info => 6,
        log::Level::Debug | log::Level::Trace => 7,
    }
}

/// Wall-clock time of day for terminal lines.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LocalTime {
    pub hour: u8,
    pub minute: u8,
    pub second: u8,
    pub millisecond: u16,
}

impl LocalTime {
    /// Now, in the machine's time zone (UTC when it cannot be read).
    pub fn now() -> LocalTime {
        let since_epoch = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap_or_default();
        let secs = since_epoch.as_secs() as libc::time_t;
        let millisecond = since_epoch.subsec_millis() as u16;
        // SAFETY: localtime_r only writes the `tm` it is given, which is a plain C struct
        // that is valid when zeroed.
        let mut tm: libc::tm = unsafe { std::mem::zeroed() };
        let converted = unsafe { !libc::localtime_r(&secs, &mut tm).is_null() };
        if converted {
            LocalTime {
                hour: tm.tm_hour as u8,
                minute: tm.tm_min as u8,
                second: tm.tm_sec as u8,
                millisecond,
            }
        } else {
            let of_day = since_epoch.as_secs() % 86_400;
            LocalTime {
                hour: (of_day / 3600) as u8,
                minute: (of_day / 60 % 60) as u8,
                second: (of_day % 60) as u8,
                millisecond,
            }
        }
    }
}

/// The module a line comes from, as an operator reads it: without the crate name and without
/// the folder that only groups modules (`honeycombd::daemon::pipeline` is `pipeline`,
/// `honeycombd::source::camera::stream` is `camera::stream`). Other crates keep their targets.
fn short_target(target: &str) -> &str {
    let Some(own) = target.strip_prefix("honeycombd::") else {
        return target;
    };
    for folder in ["daemon::", "source::", "recipe::", "sink::", "tools::"] {
        if let Some(rest) = own.strip_prefix(folder) {
            return rest;
        }
    }
    own
}

/// Appends one log line, newline included, to `out`. The target loses its `honeycombd::`
/// crate prefix, which every line would repeat. Line breaks inside the message are written
/// as `\n` so the event stays one journal entry with one priority.
///
/// ```
/// use honeycombd::daemon::logging::{format_line, LocalTime, Style};
/// let mut line = String::new();
/// let args = format_args!("camera lost");
/// format_line(&mut line, Style::Journal, log::Level::Error, "honeycombd::source::camera", &args, None);
/// assert_eq!(line, "<3>camera: camera lost\n");
/// ```
pub fn format_line(
    out: &mut String,
    style: Style,
    level: log::Level,
    target: &str,
    message: &std::fmt::Arguments,
    time: Option<LocalTime>,
) {
    let target = short_target(target);
    match style {
        Style::Journal => {
            let _ = write!(out, "<{}>{target}: ", syslog_priority(level));
        }
        Style::Terminal => {
            if let Some(t) = time {
                let _ = write!(
                    out,
                    "{:02}:{:02}:{:02}.{:03} ",
                    t.hour, t.minute, t.second, t.millisecond
                );
            }
            let _ = write!(out, "{:<5} {target}: ", level.as_str());
        }
    }
    let start = out.len();
    let _ = write!(out, "{message}");
    end_as_one_line(out, start);
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(style: Style, level: log::Level, message: &str, time: Option<LocalTime>) -> String {
        let mut out = String::new();
        format_line(
            &mut out,
            style,
            level,
            "honeycombd::daemon::pipeline",
            &format_args!("{message}"),
            time,
        );
        out
    }

    #[test]
    fn journal_lines_carry_the_syslog_priority_and_no_timestamp() {
        assert_eq!(
            line(Style::Journal, log::Level::Error, "worker died", None),
            "<3>pipeline: worker died\n"
        );
        assert_eq!(
            line(Style::Journal, log::Level::Warn, "3 frames dropped", None),
            "<4>pipeline: 3 frames dropped\n"
        );
        assert_eq!(
            line(Style::Journal, log::Level::Info, "29.9 fps", None),
            "<6>pipeline: 29.9 fps\n"
        );
        assert_eq!(
            line(Style::Journal, log::Level::Debug, "frame 7", None),
            "<7>pipeline: frame 7\n"
        );
    }

    #[test]
    fn terminal_lines_start_with_the_time() {
        let t = LocalTime {
            hour: 9,
            minute: 5,
            second: 7,
            millisecond: 42,
        };
        assert_eq!(
            line(Style::Terminal, log::Level::Warn, "link down", Some(t)),
            "09:05:07.042 WARN  pipeline: link down\n"
        );
    }

    #[test]
    fn a_multi_line_message_stays_one_line() {
        let out = line(
            Style::Journal,
            log::Level::Error,
            "first\r\nsecond\nthird",
            None,
        );
        assert_eq!(out, "<3>pipeline: first\\nsecond\\nthird\n");
        assert_eq!(out.lines().count(), 1);
    }

    #[test]
    fn foreign_targets_are_kept_whole() {
        let mut out = String::new();
        format_line(
            &mut out,
            Style::Journal,
            log::Level::Info,
            "v4l::device",
            &format_args!("x"),
            None,
        );
        assert_eq!(out, "<6>v4l::device: x\n");
    }

    #[test]
    fn level_is_read_from_the_config() {
        let c = crate::daemon::config::Config::parse("[logging]\nlevel = \"debug\"\n").unwrap();
        assert_eq!(c.logging.level, Level::Debug);
        assert_eq!(
            crate::daemon::config::Config::default().logging.level,
            Level::Info
        );
        let err =
            crate::daemon::config::Config::parse("[logging]\nlevel = \"loud\"\n").unwrap_err();
        assert!(err.contains("logging.level"), "{err}");
        assert!(err.contains("loud"), "{err}");
    }

    #[test]
    fn level_names_parse_as_in_the_config() {
        assert_eq!("warn".parse::<Level>(), Ok(Level::Warn));
        assert_eq!(" DEBUG ".parse::<Level>(), Ok(Level::Debug));
        let err = "chatty".parse::<Level>().unwrap_err();
        assert!(err.contains("chatty"), "{err}");
    }

    #[test]
    fn local_time_is_a_time_of_day() {
        let t = LocalTime::now();
        assert!(t.hour < 24 && t.minute < 60 && t.second < 61 && t.millisecond < 1000);
    }
}
