//! `honeycombd controller-sim`: the reference cutting controller on a serial port. Keeps the
//! block map as a controller would and prints what it receives until Ctrl-C: each frame, and
//! for each map version a summary and a line per node it brought with the node's millimetres
//! ([`node_lines`]; with `--json` one line per map version instead:
//! `{"map","version","nodes":[{id,x_mm,y_mm,degree}],"walls":[{a,b}]}`); at the end the map
//! it holds (id, version, counts).

use crate::link::mapwire::{WireChange, WireMap, WireNode};
use crate::link::sim::{self, Controller, Event, SimOptions};
use std::io::Write;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Serial device to listen on (the daemon's `[serial] port` is the other end).
    #[arg(long)]
    pub port: PathBuf,
    #[command(flatten)]
    pub baud: super::BaudArg,
    /// One JSON line per map version on stdout; everything else goes to stderr.
    #[arg(long)]
    pub json: bool,
    /// Do not send this share of ACKs, e.g. `10%`.
    #[arg(long, value_name = "N%", value_parser = parse_percent, default_value = "0")]
    pub drop_acks: f64,
    /// Damage this share of ACKs, e.g. `10%`.
    #[arg(long, value_name = "N%", value_parser = parse_percent, default_value = "0")]
    pub corrupt_acks: f64,
    /// Wait this long before each ACK.
    #[arg(long, value_name = "MS", default_value_t = 0)]
    pub delay_ack_ms: u64,
    /// Seed for choosing which ACKs to drop or corrupt.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

/// The nodes a map version brought, one line each with its machine millimetres (the wire
/// carries millimetres only, no pixels): every node of a whole map (or of the first version
/// held), the added and moved nodes of a change from `before`, and the ids it removed.
///
/// ```
/// use honeycombd::cli::controller_sim::node_lines;
/// use honeycombd::link::mapwire::{WireMap, WireNode};
/// let v1 = WireMap { map_id: 1, version: 1, walls: vec![],
///     nodes: vec![WireNode { id: 0, x: 10_000, y: 2_050, degree: 3 }] };
/// assert_eq!(node_lines(None, &v1, true),
///     vec!["  node     0         x_mm   100.00  y_mm    20.50  degree 3"]);
/// let mut v2 = v1.clone();
/// v2.version = 2;
/// v2.nodes.push(WireNode { id: 1, x: -500, y: 0, degree: 2 });
/// assert_eq!(node_lines(Some(&v1), &v2, false),
///     vec!["  node     1  added  x_mm    -5.00  y_mm     0.00  degree 2"]);
/// ```
pub fn node_lines(before: Option<&WireMap>, map: &WireMap, whole: bool) -> Vec<String> {
    let line = |n: &WireNode, what: &str| {
        format!(
            "  node {:5}  {what:5}  x_mm {:8.2}  y_mm {:8.2}  degree {}",
            n.id,
            n.x_mm(),
            n.y_mm(),
            n.degree
        )
    };
    match before {
        Some(before) if !whole && before.map_id == map.map_id => {
            let change = WireChange::between(before, map);
            let added = change.added_nodes.iter().map(|n| line(n, "added"));
            let moved = change.moved_nodes.iter().map(|n| line(n, "moved"));
            let removed = change
                .removed_nodes
                .iter()
                .map(|id| format!("  node {id:5}  removed"));
            added.chain(moved).chain(removed).collect()
        }
        _ => map.nodes.iter().map(|n| line(n, "")).collect(),
    }
}

/// Parses `10`, `10%` or `2.5%` as a percentage in 0..=100.
fn parse_percent(text: &str) -> Result<f64, String> {
    let number = text.trim().trim_end_matches('%');
    match number.parse::<f64>() {
        Ok(p) if (0.0..=100.0).contains(&p) => Ok(p),
        _ => Err(format!("`{text}` is not a percentage from 0% to 100%")),
    }
}

pub fn main(args: Args) -> anyhow::Result<()> {
    let mut port = crate::link::open_tool_port(&args.port, args.baud.rate)?;
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = Arc::clone(&stop);
        ctrlc::set_handler(move || stop.store(true, Ordering::Relaxed))?;
    }
    let options = SimOptions {
        drop_acks_percent: args.drop_acks,
        corrupt_acks_percent: args.corrupt_acks,
        delay_ack: Duration::from_millis(args.delay_ack_ms),
        seed: args.seed,
    };
    let stdout = std::io::stdout();
    let json = args.json;
    let controller = Controller::new(options);
    // The version before, to tell a change's added and moved nodes from the ones it kept.
    let mut held: Option<WireMap> = None;
    let controller = sim::run_with(port.as_mut(), controller, &stop, |event| {
        let mut out = stdout.lock();
        // A closed stdout (piped into `head`) must not stop the controller acknowledging.
        let _ = match (&event, json) {
            (Event::Map { map, .. }, true) => writeln!(out, "{}", map.to_json()),
            (_, true) => {
                eprintln!("{}", sim::describe(&event));
                Ok(())
            }
            (_, false) => writeln!(out, "{}", sim::describe(&event)),
        };
        if let (Event::Map { map, whole }, false) = (&event, json) {
            for line in node_lines(held.as_ref(), map, *whole) {
                let _ = writeln!(out, "{line}");
            }
        }
        if let Event::Map { map, .. } = &event {
            held = Some((*map).clone());
        }
        let _ = out.flush();
    })
    .map_err(|e| anyhow::anyhow!("{}: {e}", args.port.display()))?;
    match controller.map() {
        Some(m) => eprintln!(
            "controller-sim: holding map {} v{}: {} nodes, {} walls",
            m.map_id,
            m.version,
            m.nodes.len(),
            m.walls.len()
        ),
        None => eprintln!("controller-sim: no map received"),
    }
    eprintln!("controller-sim: {:?}", controller.stats);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::parse_percent;

    #[test]
    fn percentages() {
        assert_eq!(parse_percent("10%"), Ok(10.0));
        assert_eq!(parse_percent("2.5"), Ok(2.5));
        assert!(parse_percent("150%").is_err());
        assert!(parse_percent("lots").is_err());
    }
}
