//! The operator's view: the `[http]` config section, the board the pipeline posts its latest
//! result and figures on, the sink that posts them ([`ViewSink`]), and the small read-only
//! HTTP server that shows them (a live page, an MJPEG stream, snapshots, the latest result,
//! Prometheus metrics and a health check; see [`server`]).
//!
//! The pipeline never waits for the view. The ordering thread only swaps `Arc`s into the
//! [`Board`] (the result of every frame, and the grey frame at most `stream_fps` times a
//! second) and bumps atomic counters; drawing, JPEG and PNG encoding and all socket I/O happen
//! on the view's own threads, at reduced CPU priority. A client that reads slowly or not at
//! all only blocks its own thread, and loses frames: each part it gets is the newest picture.

pub mod metrics;
pub mod picture;
pub mod server;

use crate::calib::SharedMapping;
use crate::link::LinkMonitor;
use crate::map::MapSnapshot;
use crate::recipe::detection::Detection;
use crate::sink::stats::Stats;
use crate::sink::{FrameResult, Sink};
use crate::validate::{check_range, Invalid};
use arc_swap::ArcSwapOption;
use image::GrayImage;
use serde::{Deserialize, Serialize};
use std::net::SocketAddr;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// The `[http]` section of the config.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HttpConfig {
    /// Address and port of the view, e.g. `127.0.0.1:8080`; empty turns the view off.
    pub listen: String,
    /// Must be true for an address other than loopback; then `token` is required.
    pub allow_remote: bool,
    /// Secret every request must carry when `allow_remote` is on.
    pub token: String,
    /// Pictures per second of the MJPEG stream (and how often a new snapshot is taken).
    pub stream_fps: f64,
    /// Connections served at once; more are answered 503 and closed.
    pub max_clients: usize,
}

impl Default for HttpConfig {
    fn default() -> Self {
        HttpConfig {
            listen: String::new(),
            allow_remote: false,
            token: String::new(),
            stream_fps: 5.0,
            max_clients: 8,
        }
    }
}

/// Shortest token accepted: a guessable secret on a shop network protects nothing.
const MIN_TOKEN_LEN: usize = 16;

impl HttpConfig {
    pub fn validate(&self) -> Result<(), Invalid> {
        check_range("stream_fps", self.stream_fps, 0.1, 30.0)?;
        check_range("max_clients", self.max_clients, 1, 64)?;
        if self.listen.is_empty() {
            return Ok(());
        }
        let addr = self.address()?;
        if self.allow_remote {
            if self.token.chars().count() < MIN_TOKEN_LEN {
                return Err(Invalid::new(
                    "token",
                    format!(
                        "allow_remote needs a token of at least {MIN_TOKEN_LEN} characters (has {})",
                        self.token.chars().count()
                    ),
                ));
            }
            if self.token.chars().any(|c| !c.is_ascii_graphic()) {
                return Err(Invalid::new(
                    "token",
                    "must be printable ASCII without spaces (it travels in a header and a URL)",
                ));
            }
        } else if !addr.ip().is_loopback() {
            return Err(Invalid::new(
                "listen",
                format!(
                    "`{}` is not a loopback address; set allow_remote = true and a token to serve it",
                    self.listen
                ),
            ));
        }
        Ok(())
    }

    pub fn enabled(&self) -> bool {
        !self.listen.is_empty()
    }

    /// The `listen` value as a socket address.
    pub fn address(&self) -> Result<SocketAddr, Invalid> {
        self.listen.parse().map_err(|_| {
            Invalid::new(
                "listen",
                format!(
                    "`{}` is not an address and port such as 127.0.0.1:8080",
                    self.listen
                ),
            )
        })
    }

    /// The token requests must carry, if any.
    fn required_token(&self) -> Option<String> {
        self.allow_remote.then(|| self.token.clone())
    }
}

/// One frame's result as the view keeps it.
#[derive(Debug)]
pub struct Latest {
    pub seq: u64,
    pub timestamp_us: u64,
    pub latency_ms: f64,
    pub confidence: f64,
    pub map_status: crate::map::MapStatus,
    pub map_id: u32,
    pub map_version: u32,
    pub detection: Detection,
    /// The block map as of this frame, with each node's age, for the picture.
    pub map: Arc<MapSnapshot>,
    /// Frames since the map last took one in ([`crate::sink::overlay::Scene::unfused_frames`]).
    pub unfused_frames: u32,
    /// When it reached the sinks.
    pub at: Instant,
}

/// A grey frame with the result found on it, for the picture.
#[derive(Debug)]
pub struct Frame {
    pub result: Arc<Latest>,
    pub gray: GrayImage,
}

/// What the pipeline posts and the view's threads read: every slot is swapped whole, so a
/// reader never sees half an update and the writer never waits for a reader.
pub struct Board {
    latest: ArcSwapOption<Latest>,
    frame: ArcSwapOption<Frame>,
    stats: ArcSwapOption<Stats>,
    link: Option<LinkMonitor>,
    mapping: Option<SharedMapping>,
    latency: metrics::Histogram,
    results: AtomicU64,
    /// Results per second over the last whole second, as f64 bits.
    results_per_s: AtomicU64,
    pub(crate) started: Instant,
    pub(crate) view: metrics::ViewCounters,
}

impl Board {
    pub fn new(link: Option<LinkMonitor>, mapping: Option<SharedMapping>) -> Board {
        Board {
            mapping,
            latest: ArcSwapOption::empty(),
            frame: ArcSwapOption::empty(),
            stats: ArcSwapOption::empty(),
            link,
            latency: metrics::Histogram::default(),
            results: AtomicU64::new(0),
            results_per_s: AtomicU64::new(0),
            started: Instant::now(),
            view: metrics::ViewCounters::default(),
        }
    }

    pub fn latest(&self) -> Option<Arc<Latest>> {
        self.latest.load_full()
    }

    pub fn frame(&self) -> Option<Arc<Frame>> {
        self.frame.load_full()
    }

    pub fn stats(&self) -> Option<Arc<Stats>> {
        self.stats.load_full()
    }

    pub fn link(&self) -> Option<crate::link::LinkStats> {
        self.link.as_ref().map(|l| l.stats())
    }

    /// The calibration in use, when the daemon maps pixels to millimetres.
    pub fn mapping(&self) -> Option<Arc<crate::calib::Mapping>> {
        self.mapping.as_ref().map(|m| m.current())
    }
}

/// The sink that posts every result on the board (and the frame at most `stream_fps` times a
/// second), and owns the view's server: the view lives as long as the pipeline's sinks.
pub struct ViewSink {
    board: Arc<Board>,
    server: Option<server::Server>,
    frame_every: Duration,
    last_frame: Option<Instant>,
    second_start: Instant,
    second_results: u64,
    unfused: crate::sink::overlay::Unfused,
}

impl ViewSink {
    /// Binds the configured address and starts serving. `link` is the serial link's counters
    /// when the daemon has a link, `mapping` the calibration the daemon uses.
    pub fn start(
        config: &HttpConfig,
        link: Option<LinkMonitor>,
        mapping: Option<SharedMapping>,
    ) -> anyhow::Result<ViewSink> {
        let addr = config
            .address()
            .map_err(|i| crate::input_error(format!("key `http.{}`: {}", i.key, i.reason)))?;
        Self::start_on(config, addr, link, mapping)
    }

    /// As [`ViewSink::start`], on `addr` instead of the configured address (the demo falls
    /// back to any free port).
    pub fn start_on(
        config: &HttpConfig,
        addr: SocketAddr,
        link: Option<LinkMonitor>,
        mapping: Option<SharedMapping>,
    ) -> anyhow::Result<ViewSink> {
        config
            .validate()
            .map_err(|i| crate::input_error(format!("key `http.{}`: {}", i.key, i.reason)))?;
        let board = Arc::new(Board::new(link, mapping));
        let server = server::Server::start(addr, config, board.clone())?;
        log::info!("view: http://{}/", server.addr());
        Ok(ViewSink {
            board,
            server: Some(server),
            frame_every: Duration::from_secs_f64(1.0 / config.stream_fps),
            last_frame: None,
            second_start: Instant::now(),
            second_results: 0,
            unfused: Default::default(),
        })
    }

    /// The address actually bound (the port is known here when 0 was asked for).
    pub fn addr(&self) -> SocketAddr {
        self.server.as_ref().map(|s| s.addr()).expect("running")
    }

    pub fn board(&self) -> Arc<Board> {
        self.board.clone()
    }
}

impl Sink for ViewSink {
    fn accept(&mut self, result: &FrameResult) -> anyhow::Result<()> {
        let now = Instant::now();
        let latest = Arc::new(Latest {
            seq: result.seq,
            timestamp_us: result.timestamp_us,
            latency_ms: result.latency_ms,
            confidence: result.confidence,
            map_status: result.map_status,
            map_id: result.map.map_id,
            map_version: result.map.version,
            detection: result.detection.clone(),
            map: result.map.clone(),
            unfused_frames: self.unfused.next(result.map_status),
            at: now,
        });
        if self
            .last_frame
            .is_none_or(|t| now.duration_since(t) >= self.frame_every)
        {
            // The only copy of the frame: at most stream_fps times a second, never per client.
            self.board.frame.store(Some(Arc::new(Frame {
                result: latest.clone(),
                gray: result.gray.clone(),
            })));
            self.last_frame = Some(now);
        }
        self.board.latest.store(Some(latest));
        self.board.latency.record(result.latency_ms / 1e3);
        self.board.results.fetch_add(1, Ordering::Relaxed);
        self.second_results += 1;
        let elapsed = now.duration_since(self.second_start).as_secs_f64();
        if elapsed >= 1.0 {
            let rate = self.second_results as f64 / elapsed;
            self.board
                .results_per_s
                .store(rate.to_bits(), Ordering::Relaxed);
            self.second_start = now;
            self.second_results = 0;
        }
        Ok(())
    }

    fn statistics(&mut self, stats: &Stats) {
        self.board.stats.store(Some(Arc::new(stats.clone())));
    }

    fn finish(&mut self) -> anyhow::Result<()> {
        self.server.take();
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config(listen: &str, allow_remote: bool, token: &str) -> HttpConfig {
        HttpConfig {
            listen: listen.into(),
            allow_remote,
            token: token.into(),
            ..HttpConfig::default()
        }
    }

    #[test]
    fn remote_addresses_need_allow_remote_and_a_long_token() {
        assert!(config("", false, "").validate().is_ok());
        assert!(config("127.0.0.1:8080", false, "").validate().is_ok());
        assert!(config("[::1]:8080", false, "").validate().is_ok());
        let e = config("0.0.0.0:8080", false, "").validate().unwrap_err();
        assert_eq!(e.key, "listen");
        assert!(e.reason.contains("allow_remote"), "{e}");
        let e = config("0.0.0.0:8080", true, "short")
            .validate()
            .unwrap_err();
        assert_eq!(e.key, "token");
        let e = config("0.0.0.0:8080", true, "sixteen chars ok")
            .validate()
            .unwrap_err();
        assert!(e.reason.contains("spaces"), "{e}");
        assert!(config("0.0.0.0:8080", true, "0123456789abcdef")
            .validate()
            .is_ok());
        let e = config("localhost:8080", false, "").validate().unwrap_err();
        assert!(e.reason.contains("not an address"), "{e}");
    }
}
