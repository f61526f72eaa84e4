//! `honeycombd demo`, the README's first command: on its own it plays the bundled recording
//! through the pipeline and the serial link to the reference controller, serves the view,
//! and ends by itself with its figures printed.

use std::process::Command;
use std::time::{Duration, Instant};

#[test]
fn the_demo_delivers_the_map_to_the_controller_and_ends_by_itself() {
    let overlay = tempfile::tempdir().unwrap();
    let started = Instant::now();
    let out = Command::new(env!("CARGO_BIN_EXE_honeycombd"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args(["demo", "--seconds", "4", "--overlay"])
        .arg(overlay.path().join("overlay.png"))
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        started.elapsed() < Duration::from_secs(30),
        "the demo ran {:?}",
        started.elapsed()
    );
    assert!(stdout.contains("view: http://127.0.0.1:"), "{stdout}");
    let map_line = stdout
        .lines()
        .find(|l| l.starts_with("controller: map "))
        .unwrap_or_else(|| panic!("the controller received no map:\n{stdout}"));
    let nodes: u32 = map_line
        .split(": ")
        .nth(2)
        .and_then(|rest| rest.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no node count in `{map_line}`"));
    assert!(nodes > 50, "{map_line}");
    assert!(overlay.path().join("overlay.png").exists());
}
