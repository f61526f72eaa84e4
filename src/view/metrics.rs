//! What the view says in numbers: the capture-to-sink latency histogram, the faults an
//! operator must not miss, `/metrics` in the Prometheus text format and `/healthz`.
//!
//! Every figure on the page comes from `/metrics`, so the page, a site's Prometheus and the
//! health check never disagree. Link counters are taken from [`LinkStats`] field by field,
//! so a counter added to the link appears here without a change.
//!
//! [`LinkStats`]: crate::link::LinkStats

use crate::link::LinkState;
use crate::view::Board;
use std::fmt::Write;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::time::Duration;

/// Upper bounds of the latency buckets in seconds: fine around the 50 ms target.
pub const BUCKETS_S: [f64; 12] = [
    0.005, 0.01, 0.02, 0.03, 0.04, 0.05, 0.075, 0.1, 0.15, 0.25, 0.5, 1.0,
];

/// A cumulative histogram that the ordering thread fills without a lock or an allocation.
#[derive(Default)]
pub struct Histogram {
    /// Observations per bucket (not cumulative); the last is above every bound.
    counts: [AtomicU64; BUCKETS_S.len() + 1],
    sum_us: AtomicU64,
}

impl Histogram {
    pub fn record(&self, seconds: f64) {
        let bucket = BUCKETS_S
            .iter()
            .position(|&b| seconds <= b)
            .unwrap_or(BUCKETS_S.len());
        self.counts[bucket].fetch_add(1, Ordering::Relaxed);
        self.sum_us
            .fetch_add((seconds * 1e6).max(0.0) as u64, Ordering::Relaxed);
    }

    /// Cumulative counts per bound (the last is `+Inf`, the total) and the sum in seconds.
    pub fn snapshot(&self) -> ([u64; BUCKETS_S.len() + 1], f64) {
        let mut cumulative = [0u64; BUCKETS_S.len() + 1];
        let mut total = 0;
        for (c, n) in cumulative.iter_mut().zip(&self.counts) {
            total += n.load(Ordering::Relaxed);
            *c = total;
        }
        (cumulative, self.sum_us.load(Ordering::Relaxed) as f64 / 1e6)
    }
}

/// Frames stop "flowing" when the newest result is older than this.
pub const FLOW_TIMEOUT: Duration = Duration::from_secs(2);

/// Fewer nodes than this in the newest result means no honeycomb in view.
const MIN_NODES: usize = 3;

/// A fault, as the page's banner and the `reason` label of `honeycombd_fault` name it.
/// `health` faults make `/healthz` answer 503.
pub struct Fault {
    pub reason: String,
    pub health: bool,
}

/// The faults in force now, most serious first.
pub fn faults(board: &Board) -> Vec<Fault> {
    let mut faults = Vec::new();
    let stats = board.stats();
    let state = stats.as_ref().map(|s| s.source_state.to_string());
    let state = state.as_deref();
    let latest = board.latest();
    let age = latest.as_ref().map(|l| l.at.elapsed());
    match state {
        Some("lost") | Some("reopening") | Some("stalled") => faults.push(Fault {
            reason: format!("camera {}", state.unwrap_or_default()),
            health: true,
        }),
        _ => {}
    }
    if faults.is_empty() {
        match age {
            None if board.started.elapsed() > FLOW_TIMEOUT => faults.push(Fault {
                reason: "no frames yet".into(),
                health: true,
            }),
            Some(a) if a > FLOW_TIMEOUT => faults.push(Fault {
                reason: format!("no frames for {:.0} s", a.as_secs_f64()),
                health: true,
            }),
            _ => {}
        }
    }
    if let Some(link) = board.link() {
        match link.state {
            LinkState::Connected => {}
            LinkState::Closed => faults.push(Fault {
                reason: "serial link closed".into(),
                health: true,
            }),
            LinkState::Unresponsive => faults.push(Fault {
                reason: "serial link unresponsive".into(),
                health: true,
            }),
        }
    }
    if let (Some(m), Some(l)) = (board.mapping(), &latest) {
        if let Err(e) = m.check_image_size(l.detection.width, l.detection.height) {
            faults.push(Fault {
                reason: format!("calibration for another resolution: {e}"),
                health: false,
            });
        }
    }
    if let Some(l) = &latest {
        if l.detection.nodes.len() < MIN_NODES {
            faults.push(Fault {
                reason: "no honeycomb in view".into(),
                health: false,
            });
        }
    }
    faults
}

/// `/healthz`: `None` when frames flow and the link is up, else the reasons, one a line.
pub fn health(board: &Board) -> Option<String> {
    let reasons: Vec<String> = faults(board)
        .into_iter()
        .filter(|f| f.health)
        .map(|f| f.reason)
        .collect();
    (!reasons.is_empty()).then(|| reasons.join("\n") + "\n")
}

/// Writes one metric family in the text format: help, type and its samples.
struct Out(String);

impl Out {
    fn family(&mut self, name: &str, kind: &str, help: &str) {
        let _ = writeln!(self.0, "# HELP {name} {help}\n# TYPE {name} {kind}");
    }

    fn sample(&mut self, name: &str, labels: &str, value: f64) {
        let _ = if labels.is_empty() {
            writeln!(self.0, "{name} {value}")
        } else {
            writeln!(self.0, "{name}{{{labels}}} {value}")
        };
    }

    fn one(&mut self, name: &str, kind: &str, help: &str, value: f64) {
        self.family(name, kind, help);
        self.sample(name, "", value);
    }
}

/// A label value with `\`, `"` and newlines escaped as the format asks.
fn label(value: &str) -> String {
    value
        .replace('\\', "\\\\")
        .replace('"', "\\\"")
        .replace('\n', "\\n")
}

/// The whole `/metrics` page.
pub fn render(board: &Board) -> String {
    let mut out = Out(String::with_capacity(4096));
    let stats = board.stats();
    let latest = board.latest();

    out.one(
        "honeycombd_uptime_seconds",
        "gauge",
        "Seconds since the view started.",
        board.started.elapsed().as_secs_f64(),
    );
    // The pipeline's own figures, as of its last statistics interval.
    let state = stats
        .as_ref()
        .map_or_else(|| "starting".to_string(), |s| s.source_state.to_string());
    out.family(
        "honeycombd_source_state",
        "gauge",
        "1 for the source's current state (streaming, lost, reopening, stalled, replay, ended).",
    );
    out.sample(
        "honeycombd_source_state",
        &format!("state=\"{}\"", label(&state)),
        1.0,
    );
    if let Some(s) = &stats {
        let counters = [
            (
                "honeycombd_frames_in_total",
                "Frames taken from the source.",
                s.frames_in,
            ),
            (
                "honeycombd_frames_dropped_total",
                "Frames dropped because the workers were behind.",
                s.dropped,
            ),
            (
                "honeycombd_frames_bad_total",
                "Frames rejected as corrupt.",
                s.bad,
            ),
            (
                "honeycombd_source_skipped_total",
                "Older frames the driver delivered, skipped unseen.",
                s.source.skipped,
            ),
            (
                "honeycombd_source_reopens_total",
                "Times the camera was opened again after a failure.",
                s.source.reopens,
            ),
        ];
        for (name, help, value) in counters {
            out.one(name, "counter", help, value as f64);
        }
        out.one(
            "honeycombd_input_frames_per_second",
            "gauge",
            "Frames per second taken from the source over the last statistics interval.",
            s.fps_in,
        );
        out.one(
            "honeycombd_workers",
            "gauge",
            "Detection worker threads.",
            s.workers as f64,
        );
        out.one(
            "honeycombd_capture_to_sink_p50_seconds",
            "gauge",
            "Median capture-to-sink latency of the last 1024 results.",
            s.capture_to_sink_ms.p50 / 1e3,
        );
        out.one(
            "honeycombd_capture_to_sink_p99_seconds",
            "gauge",
            "99th percentile capture-to-sink latency of the last 1024 results.",
            s.capture_to_sink_ms.p99 / 1e3,
        );
    }
    // What the view saw itself, live.
    out.one(
        "honeycombd_results_total",
        "counter",
        "Results delivered to the sinks.",
        board.results.load(Ordering::Relaxed) as f64,
    );
    out.one(
        "honeycombd_results_per_second",
        "gauge",
        "Results delivered per second over the last second.",
        f64::from_bits(board.results_per_s.load(Ordering::Relaxed)),
    );
    let (cumulative, sum) = board.latency.snapshot();
    let name = "honeycombd_capture_to_sink_latency_seconds";
    out.family(
        name,
        "histogram",
        "Time from a frame entering the pipeline to its result reaching the sinks.",
    );
    for (bound, count) in BUCKETS_S.iter().zip(&cumulative) {
        out.sample(
            &format!("{name}_bucket"),
            &format!("le=\"{bound}\""),
            *count as f64,
        );
    }
    let total = cumulative[BUCKETS_S.len()] as f64;
    out.sample(&format!("{name}_bucket"), "le=\"+Inf\"", total);
    out.sample(&format!("{name}_sum"), "", sum);
    out.sample(&format!("{name}_count"), "", total);
    if let Some(l) = &latest {
        out.one(
            "honeycombd_result_seq",
            "gauge",
            "Source sequence number of the newest result.",
            l.seq as f64,
        );
        out.one(
            "honeycombd_result_age_seconds",
            "gauge",
            "Seconds since the newest result reached the sinks.",
            l.at.elapsed().as_secs_f64(),
        );
        out.one(
            "honeycombd_nodes",
            "gauge",
            "Nodes in the newest result.",
            l.detection.nodes.len() as f64,
        );
        out.one(
            "honeycombd_confidence",
            "gauge",
            "Confidence (0..1) that the newest frame shows a whole honeycomb.",
            l.confidence,
        );
        out.one(
            "honeycombd_map_version",
            "gauge",
            "Version of the block map after the newest result.",
            f64::from(l.map_version),
        );
        out.one(
            "honeycombd_walls",
            "gauge",
            "Walls between nodes in the newest result.",
            l.detection.edges.len() as f64,
        );
    }
    if let Some(link) = board.link() {
        render_link(&mut out, &link);
    }
    if let Some(m) = board.mapping() {
        let form = match m.camera() {
            Some(c) => format!("camera model {}x{}", c.width, c.height),
            None => "flat (scale or homography)".into(),
        };
        out.family(
            "honeycombd_calibration_info",
            "gauge",
            "1 for the calibration in use; form says which.",
        );
        out.sample(
            "honeycombd_calibration_info",
            &format!("form=\"{}\"", label(&form)),
            1.0,
        );
        out.one(
            "honeycombd_block_height_mm",
            "gauge",
            "Height of the block's top face the calibration maps onto, mm.",
            m.block_height_mm(),
        );
        if let Some(rms) = m.reprojection_rms_px() {
            out.one(
                "honeycombd_calibration_rms_px",
                "gauge",
                "Reprojection RMS the calibration in use was made with, pixels.",
                rms,
            );
        }
    }
    board.view.render(&mut out);
    out.family(
        "honeycombd_fault",
        "gauge",
        "1 for each fault in force; the reason says which.",
    );
    for f in faults(board) {
        out.sample(
            "honeycombd_fault",
            &format!("reason=\"{}\"", label(&f.reason)),
            1.0,
        );
    }
    out.0
}

/// The link's counters by field name, and its string fields (state, mode) as labels.
fn render_link(out: &mut Out, link: &crate::link::LinkStats) {
    out.one(
        "honeycombd_link_up",
        "gauge",
        "1 while the serial port is open and the controller answers.",
        f64::from(u8::from(link.state == LinkState::Connected)),
    );
    let Ok(serde_json::Value::Object(fields)) = serde_json::to_value(link) else {
        return;
    };
    for (key, value) in fields {
        match value {
            // The link's present settings; every other number is a count since start.
            serde_json::Value::Number(n) if key == "chunk_size" => out.one(
                "honeycombd_link_chunk_size_bytes",
                "gauge",
                "Serial link: body bytes per chunk now.",
                n.as_f64().unwrap_or(0.0),
            ),
            serde_json::Value::Number(n) if key.ends_with("_ms") => out.one(
                &format!("honeycombd_link_{}_seconds", key.trim_end_matches("_ms")),
                "gauge",
                &format!(
                    "Serial link: {} now.",
                    key.trim_end_matches("_ms").replace('_', " ")
                ),
                n.as_f64().unwrap_or(0.0) / 1e3,
            ),
            serde_json::Value::Number(n) => out.one(
                &format!("honeycombd_link_{key}_total"),
                "counter",
                &format!("Serial link: {}.", key.replace('_', " ")),
                n.as_f64().unwrap_or(0.0),
            ),
            serde_json::Value::String(s) => {
                let name = format!("honeycombd_link_{key}");
                out.family(&name, "gauge", &format!("1 for the link's current {key}."));
                out.sample(&name, &format!("{key}=\"{}\"", label(&s)), 1.0);
            }
            _ => {}
        }
    }
}

/// The view's own figures.
#[derive(Default)]
pub struct ViewCounters {
    pub clients: AtomicUsize,
    pub rejected: AtomicU64,
    pub encoded: AtomicU64,
}

impl ViewCounters {
    fn render(&self, out: &mut Out) {
        out.one(
            "honeycombd_view_clients",
            "gauge",
            "Connections the view is serving now.",
            self.clients.load(Ordering::Relaxed) as f64,
        );
        out.one(
            "honeycombd_view_rejected_total",
            "counter",
            "Connections refused because max_clients were being served.",
            self.rejected.load(Ordering::Relaxed) as f64,
        );
        out.one(
            "honeycombd_view_pictures_encoded_total",
            "counter",
            "Overlay pictures encoded as JPEG for the stream and snapshots.",
            self.encoded.load(Ordering::Relaxed) as f64,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn histogram_buckets_are_cumulative_and_bounds_inclusive() {
        let h = Histogram::default();
        for s in [0.001, 0.005, 0.0051, 0.2, 3.0] {
            h.record(s);
        }
        let (c, sum) = h.snapshot();
        assert_eq!(c[0], 2, "0.001 and 0.005 are <= 0.005");
        assert_eq!(c[1], 3);
        assert_eq!(c[8], 3, "nothing up to 0.15 more");
        assert_eq!(c[9], 4, "0.2 <= 0.25");
        assert_eq!(c[BUCKETS_S.len() - 1], 4, "3 s is above 1 s");
        assert_eq!(c[BUCKETS_S.len()], 5);
        assert!((sum - 3.2111).abs() < 1e-5, "{sum}");
    }

    #[test]
    fn label_values_are_escaped() {
        assert_eq!(label("a\"b\\c\nd"), "a\\\"b\\\\c\\nd");
    }
}
