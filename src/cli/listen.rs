//! `honeycombd listen`: decodes and prints serial protocol traffic for someone debugging a
//! controller. It only listens, never answers: connect it to a second adapter tapping the line
//! (the daemon holds its own port exclusively). Besides each frame it prints each map version
//! it could follow whole from the MAP chunks it saw, with a line per node the version brought
//! and its millimetres (as `controller-sim` does).

use crate::cli::controller_sim::node_lines;
use crate::link::mapwire::{MapReceiver, Received};
use crate::link::protocol::{self, Decoder, Message};
use crate::link::sim;
use std::io::{Read, Write};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Instant;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Serial device to read.
    #[arg(long)]
    pub port: PathBuf,
    #[command(flatten)]
    pub baud: super::BaudArg,
    /// Also print each frame's bytes in hex.
    #[arg(long)]
    pub hex: bool,
}

pub fn main(args: Args) -> anyhow::Result<()> {
    let mut port = crate::link::open_tool_port(&args.port, args.baud.rate)?;
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = Arc::clone(&stop);
        ctrlc::set_handler(move || stop.store(true, Ordering::Relaxed))?;
    }
    let start = Instant::now();
    let mut decoder = Decoder::new();
    let mut maps = MapReceiver::new();
    // The version before, to tell a change's added and moved nodes from the ones it kept.
    let mut held: Option<crate::link::mapwire::WireMap> = None;
    let mut frame_bytes = Vec::new();
    let mut buf = [0u8; 1024];
    let stdout = std::io::stdout();
    while !stop.load(Ordering::Relaxed) {
        let n = match port.read(&mut buf) {
            Ok(n) => n,
            Err(e) if e.kind() == std::io::ErrorKind::TimedOut => continue,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            Err(e) => anyhow::bail!("{}: {e}", args.port.display()),
        };
        for &byte in &buf[..n] {
            if frame_bytes.len() <= protocol::MAX_WIRE_FRAME {
                frame_bytes.push(byte);
            }
            let Some(result) = decoder.push(byte) else {
                if byte == 0 {
                    frame_bytes.clear();
                }
                continue;
            };
            let t = start.elapsed().as_secs_f64();
            let mut out = stdout.lock();
            let _ = match &result {
                Ok(frame) => writeln!(out, "{t:10.3}  seq {:5}  {}", frame.seq, frame.message),
                Err(e) => writeln!(out, "{t:10.3}  damaged: {e}"),
            };
            if let Ok(frame) = &result {
                match &frame.message {
                    Message::Hello { .. } => maps.new_session(),
                    Message::Map(chunk) => {
                        let whole = chunk.base == 0;
                        match maps.take(chunk.clone()) {
                            Received::Applied => {
                                let map = maps.map().expect("just applied");
                                let _ = writeln!(out, "{t:10.3}  {}", sim::summary(map, whole));
                                for line in node_lines(held.as_ref(), map, whole) {
                                    let _ = writeln!(out, "          {line}");
                                }
                                held = Some(map.clone());
                            }
                            // A listener cannot ask; it follows again from the next whole map.
                            Received::NeedWhole(gap) => {
                                let _ = writeln!(out, "{t:10.3}  cannot follow the map: {gap}");
                            }
                            _ => {}
                        }
                    }
                    _ => {}
                }
            }
            if args.hex {
                let _ = writeln!(out, "            {}", protocol::hex(&frame_bytes));
            }
            frame_bytes.clear();
        }
    }
    Ok(())
}
