//! The minimum Rust version in Cargo.toml is true: no locked dependency asks for a newer
//! compiler (clippy's `incompatible_msrv`, run by `.ci/run`, checks the standard library
//! calls of the crate's own code against the same version).

use std::process::Command;

/// `1.89` and `1.89.0` alike as [1, 89, 0].
fn version(text: &str) -> [u64; 3] {
    let mut parts = [0; 3];
    for (part, text) in parts.iter_mut().zip(text.split('.')) {
        *part = text.parse().unwrap();
    }
    parts
}

/// The host's target triple, from the compiler cargo uses.
fn host_triple() -> String {
    let rustc = std::env::var("RUSTC").unwrap_or_else(|_| "rustc".into());
    let out = Command::new(rustc).arg("-vV").output().unwrap();
    let text = String::from_utf8(out.stdout).unwrap();
    text.lines()
        .find_map(|l| l.strip_prefix("host: "))
        .expect("rustc -vV names the host")
        .to_string()
}

#[test]
fn the_stated_rust_version_covers_every_locked_dependency() {
    // Only the host's dependencies: a fresh machine has downloaded just those (cargo fetches
    // Windows-only crates such as anstyle-wincon only when asked to), and offline keeps the
    // test from reaching the network.
    let out = Command::new(env!("CARGO"))
        .args(["metadata", "--format-version", "1", "--locked", "--offline"])
        .args(["--filter-platform", &host_triple()])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let metadata: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let resolved: Vec<&str> = metadata["resolve"]["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| n["id"].as_str().unwrap())
        .collect();
    let packages = metadata["packages"].as_array().unwrap();
    let ours = packages
        .iter()
        .find(|p| p["name"] == "honeycombd")
        .and_then(|p| p["rust_version"].as_str())
        .expect("Cargo.toml states a rust-version");
    let newest = packages
        .iter()
        .filter(|p| resolved.contains(&p["id"].as_str().unwrap()))
        .filter_map(|p| Some((p["rust_version"].as_str()?, p["name"].as_str()?)))
        .max_by_key(|(v, _)| version(v))
        .unwrap();
    assert!(
        version(newest.0) <= version(ours),
        "{} needs Rust {}, Cargo.toml says {ours}",
        newest.1,
        newest.0
    );
}
