//! A serial cable for tests and benchmarks: joins the master sides of two kernel pty pairs,
//! delivers bytes at the pace of a real line (start, 8 data and stop bit per byte) and damages
//! them on request, at random rates in each direction or one byte in every N.

use crate::link::sim::testmap::Rng;
use serialport::{SerialPort, TTYPort};
use std::collections::VecDeque;
use std::io::{Read, Write};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// How the line treats the bytes.
#[derive(Debug, Clone, PartialEq)]
pub struct LineOptions {
    /// Bits per second with 10 bits a byte (8N1); 0 = as fast as the ptys go.
    pub baud: u32,
    /// Chance of each daemon → controller byte to be replaced by another value.
    pub error_rate_down: f64,
    /// The same, controller → daemon.
    pub error_rate_up: f64,
    /// Also damage every N-th daemon → controller byte (0: none).
    pub every_nth_down: u64,
    pub seed: u64,
}

impl Default for LineOptions {
    fn default() -> Self {
        LineOptions {
            baud: 0,
            error_rate_down: 0.0,
            error_rate_up: 0.0,
            every_nth_down: 0,
            seed: 1,
        }
    }
}

/// What crossed the line.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LineStats {
    pub bytes_down: u64,
    pub bytes_up: u64,
    pub damaged_down: u64,
    pub damaged_up: u64,
}

/// The running line; [`Line::stop`] ends it.
pub struct Line {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<LineStats>>,
}

struct Direction {
    pending: VecDeque<u8>,
    credit: f64,
    /// Most bytes the line may owe: 10 ms of line time (an idle line saves up no more).
    cap: f64,
    rate: f64,
    every_nth: u64,
    count: u64,
    damaged: u64,
}

impl Direction {
    fn new(rate: f64, every_nth: u64, bytes_per_s: f64) -> Direction {
        Direction {
            pending: VecDeque::new(),
            credit: 0.0,
            cap: (bytes_per_s / 100.0).max(16.0),
            rate,
            every_nth,
            count: 0,
            damaged: 0,
        }
    }

    /// Moves what the line has carried by now from `pending` to `to`, damaging some.
    fn carry(&mut self, to: &mut TTYPort, bytes: f64, rng: &mut Rng, out: &mut Vec<u8>) {
        self.credit = if bytes.is_infinite() {
            f64::INFINITY
        } else {
            (self.credit + bytes).min(self.cap)
        };
        out.clear();
        while self.credit >= 1.0 {
            let Some(mut b) = self.pending.pop_front() else {
                self.credit = self.credit.min(1.0);
                break;
            };
            self.credit -= 1.0;
            self.count += 1;
            let nth = self.every_nth > 0 && self.count.is_multiple_of(self.every_nth);
            if nth || (self.rate > 0.0 && rng.unit() < self.rate) {
                b ^= (rng.below(255) + 1) as u8;
                self.damaged += 1;
            }
            out.push(b);
        }
        if !out.is_empty() {
            // The far side not reading (a test's controller gone) must not stop the line.
            let _ = to.write_all(out);
        }
    }
}

impl Line {
    /// Starts carrying bytes between `daemon_side` and `controller_side` (pty masters).
    pub fn start(
        mut daemon_side: TTYPort,
        mut controller_side: TTYPort,
        options: LineOptions,
    ) -> std::io::Result<Line> {
        daemon_side.set_timeout(Duration::from_millis(1))?;
        controller_side.set_timeout(Duration::from_millis(1))?;
        let stop = Arc::new(AtomicBool::new(false));
        let thread = {
            let stop = Arc::clone(&stop);
            std::thread::Builder::new()
                .name("serial-line".into())
                .spawn(move || {
                    let bytes_per_s = options.baud as f64 / 10.0;
                    let mut down = Direction::new(
                        options.error_rate_down,
                        options.every_nth_down,
                        bytes_per_s,
                    );
                    let mut up = Direction::new(options.error_rate_up, 0, bytes_per_s);
                    let mut rng = Rng(options.seed);
                    let mut buf = [0u8; 4096];
                    let mut out = Vec::with_capacity(4096);
                    let mut last = Instant::now();
                    let mut stats = LineStats::default();
                    while !stop.load(Ordering::Relaxed) {
                        if let Ok(n) = daemon_side.read(&mut buf) {
                            down.pending.extend(&buf[..n]);
                            stats.bytes_down += n as u64;
                        }
                        if let Ok(n) = controller_side.read(&mut buf) {
                            up.pending.extend(&buf[..n]);
                            stats.bytes_up += n as u64;
                        }
                        let now = Instant::now();
                        let bytes = if options.baud == 0 {
                            f64::INFINITY
                        } else {
                            now.duration_since(last).as_secs_f64() * bytes_per_s
                        };
                        last = now;
                        down.carry(&mut controller_side, bytes, &mut rng, &mut out);
                        up.carry(&mut daemon_side, bytes, &mut rng, &mut out);
                    }
                    stats.damaged_down = down.damaged;
                    stats.damaged_up = up.damaged;
                    stats
                })?
        };
        Ok(Line {
            stop,
            thread: Some(thread),
        })
    }

    /// Stops the line and says what crossed it.
    pub fn stop(mut self) -> LineStats {
        self.stop.store(true, Ordering::Relaxed);
        self.thread
            .take()
            .and_then(|t| t.join().ok())
            .unwrap_or_default()
    }
}

impl Drop for Line {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
