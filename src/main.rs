//! The `honeycombd` command: the daemon (`run`) and the tools around it.

use clap::{Parser, Subcommand};
use honeycombd::cli;

#[derive(Parser)]
#[command(
    name = "honeycombd",
    version,
    about = "Finds honeycomb walls and nodes in camera frames and sends the nodes to the cutting controller"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run the daemon: camera → pipeline → sinks (serial link, JSON, overlays).
    Run(cli::run::Args),
    /// Replay a recording, an image directory or an image through the same pipeline and sinks.
    Replay(cli::replay::Args),
    /// The whole product on a machine with no camera and no controller.
    Demo(cli::demo::Args),
    /// Detect walls and nodes in image files.
    Detect(cli::detect::Args),
    /// Measure a recipe against ground truth.
    Eval(cli::eval::Args),
    /// Render synthetic honeycomb frames with exact ground truth.
    Synth(cli::synth::Args),
    /// Calibrate the camera and the table from chessboard views.
    Calibrate(cli::calibrate::Args),
    /// Pick recipe parameters for a new camera from a few unlabelled frames.
    Tune(cli::tune::Args),
    /// Validate a config file without starting anything.
    CheckConfig(cli::check_config::Args),
    /// List V4L2 cameras with their formats, sizes, rates and controls.
    Devices(cli::devices::Args),
    /// Record frames from a camera in its own pixel format.
    Record(cli::record::Args),
    /// A reference cutting controller that speaks the serial protocol.
    ControllerSim(cli::controller_sim::Args),
    /// Decode and print serial protocol traffic.
    Listen(cli::listen::Args),
    /// Time the stages, recipes and pipeline.
    Bench(cli::bench::Args),
}

fn main() {
    let cli = Cli::try_parse().unwrap_or_else(|e| {
        if !e.use_stderr() {
            e.exit(); // --help and --version: their text on stdout, exit 0
        }
        // A bad command-line value is bad input like any other: one line, exit 2.
        let text = e.to_string();
        eprintln!("{}", text.lines().next().unwrap_or("error: bad arguments"));
        std::process::exit(2);
    });
    if !matches!(cli.command, Command::Run(_)) {
        // The tools write results to stdout, often into `head` or `jq`: a reader that goes
        // away ends them quietly, as it ends any Unix filter, instead of a panic in `println!`.
        // The daemon keeps the ignored SIGPIPE that systemd gives services: a restarted
        // journal must not kill it.
        // SAFETY: called before any thread starts; SIG_DFL is a valid disposition.
        unsafe {
            libc::signal(libc::SIGPIPE, libc::SIG_DFL);
        }
    }
    let result = match cli.command {
        Command::Run(a) => cli::run::main(a),
        Command::Replay(a) => cli::replay::main(a),
        Command::Demo(a) => cli::demo::main(a),
        Command::Detect(a) => cli::detect::main(a),
        Command::Eval(a) => cli::eval::main(a),
        Command::Synth(a) => cli::synth::main(a),
        Command::Calibrate(a) => cli::calibrate::main(a),
        Command::Tune(a) => cli::tune::main(a),
        Command::CheckConfig(a) => cli::check_config::main(a),
        Command::Devices(a) => cli::devices::main(a),
        Command::Record(a) => cli::record::main(a),
        Command::ControllerSim(a) => cli::controller_sim::main(a),
        Command::Listen(a) => cli::listen::main(a),
        Command::Bench(a) => cli::bench::main(a),
    };
    if let Err(err) = result {
        // One line, whatever the depth of the cause chain: the journal and the operator read it.
        let style = honeycombd::daemon::logging::Style::detect();
        eprint!(
            "{}",
            honeycombd::daemon::logging::fatal_line(style, &format!("{err:#}"))
        );
        let bad_input = err
            .chain()
            .any(|cause| cause.downcast_ref::<honeycombd::InputError>().is_some());
        std::process::exit(if bad_input { 2 } else { 1 });
    }
}

#[cfg(test)]
mod tests {
    use clap::CommandFactory;

    /// clap checks the argument definitions (ids, conflicts, flattened groups) only when a
    /// command is built in a debug build: build every subcommand here.
    #[test]
    fn the_command_line_definition_is_consistent() {
        super::Cli::command().debug_assert();
    }
}
