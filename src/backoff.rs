//! The re-open back-off the camera and the serial port share: how long to wait before the
//! next attempt to open a device that has gone away. A leaf module (it imports nothing of the
//! crate), so the source and the link each use it without knowing of the other.

use std::time::Duration;

/// Delays between attempts to open a device: the first is `min`, each further one twice the
/// last up to `max`, and [`Backoff::reset`] after a success starts over at `min`. Doubling
/// finds a device that comes back quickly at once and costs next to nothing while one stays
/// away; the cap bounds how long a returned device waits unused.
///
/// ```
/// use honeycombd::backoff::Backoff;
/// use std::time::Duration;
/// let mut backoff = Backoff::new(250, 900);
/// let delays: Vec<u128> = (0..4).map(|_| backoff.next_delay().as_millis()).collect();
/// assert_eq!(delays, [250, 500, 900, 900]);
/// backoff.reset();
/// assert_eq!(backoff.next_delay(), Duration::from_millis(250));
/// ```
#[derive(Debug, Clone)]
pub struct Backoff {
    min: Duration,
    max: Duration,
    next: Duration,
}

impl Backoff {
    /// Delays from `min_ms` up to `max_ms` milliseconds.
    pub fn new(min_ms: u64, max_ms: u64) -> Backoff {
        let min = Duration::from_millis(min_ms);
        Backoff {
            min,
            max: Duration::from_millis(max_ms).max(min),
            next: min,
        }
    }

    /// The wait before the next attempt; the one after it will be twice as long (capped).
    pub fn next_delay(&mut self) -> Duration {
        let delay = self.next;
        self.next = (self.next * 2).min(self.max);
        delay
    }

    /// After a successful open: the next failure waits the shortest delay again.
    pub fn reset(&mut self) {
        self.next = self.min;
    }
}
