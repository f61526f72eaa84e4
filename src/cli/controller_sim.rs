//! `honeycombd controller-sim`: the reference cutting controller on a serial port. Keeps the
//! block map as a controller would and prints what it receives (with `--json` one line per map
//! version: `{"map","version","nodes":[{id,x_mm,y_mm,degree}],"walls":[{a,b}]}`) until Ctrl-C;
//! at the end the map it holds (id, version, counts).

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
