//! Two programs on one serial line in the integration tests: each opens the device path of
//! its own kernel pty pair, and [`bridge`] joins the pairs' master sides.

use serialport::SerialPort;
use std::io::{Read, Write};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// Joins the master sides of two pty pairs, so that two programs can each open a device path.
pub fn bridge(
    mut a: serialport::TTYPort,
    mut b: serialport::TTYPort,
    stop: Arc<AtomicBool>,
) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        a.set_timeout(Duration::from_millis(2)).unwrap();
        b.set_timeout(Duration::from_millis(2)).unwrap();
        let mut buf = [0u8; 4096];
        while !stop.load(Ordering::Relaxed) {
            if let Ok(n) = a.read(&mut buf) {
                let _ = b.write_all(&buf[..n]);
            }
            if let Ok(n) = b.read(&mut buf) {
                let _ = a.write_all(&buf[..n]);
            }
        }
    })
}
