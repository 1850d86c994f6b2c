//! `bench`: the HIL bench controller command line. It parses arguments, calls the rig
//! library (`rig`) and the other libraries, and prints; loops, engines, formats and
//! reports live in the libraries, where tests call them in-process.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod campaign_cmd;
mod dbc_cmd;
mod ecu_cmd;
mod gateway_cmd;
mod output;
mod plant_cmd;
mod rig_cmd;
mod run_cmd;
mod signals;

/// HIL bench controller for automotive CAN networks.
#[derive(Parser)]
#[command(name = "bench", version, about, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Check, decode, encode and list DBC files.
    #[command(subcommand)]
    Dbc(dbc_cmd::DbcCommand),
    /// Run the vehicle model open loop and print its metrics.
    #[command(subcommand)]
    Plant(plant_cmd::PlantCommand),
    /// Run sides of the rig (the plant) on CAN or the simulated bus.
    #[command(subcommand)]
    Rig(rig_cmd::RigCommand),
    /// Emulated ECUs: the VDC on CAN, in-process closed-loop runs, FMVSS 126.
    #[command(subcommand)]
    Ecu(ecu_cmd::EcuCommand),
    /// Forward between two CAN branches through a fault script, logging every action.
    Gateway(gateway_cmd::GatewayArgs),
    /// The default rig in closed loop: plant, VDC and the gateway between B1 and B2.
    Run(run_cmd::RunArgs),
    /// A fault-injection campaign in virtual time (default: the paper's C1 campaign):
    /// Tables 1 and 2, loss maps, the faults the vehicle survives.
    Campaign(campaign_cmd::CampaignArgs),
}

/// Real-time setup of the calling thread (`rig::rt`), each refused step said once.
fn realtime(priority: Option<i32>, cpu: Option<usize>) -> rig::rt::RtReport {
    let report = rig::rt::setup(rig::rt::RtRequest { priority, cpu });
    for what in &report.refused {
        eprintln!("warning: {what}; running without it");
    }
    report
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Dbc(cmd) => dbc_cmd::run(cmd),
        Command::Plant(cmd) => plant_cmd::run(cmd),
        Command::Rig(cmd) => rig_cmd::run(cmd),
        Command::Gateway(args) => gateway_cmd::run(args),
        Command::Ecu(cmd) => ecu_cmd::run(cmd),
        Command::Run(args) => run_cmd::run(args),
        Command::Campaign(args) => campaign_cmd::run(args),
    };
    match result {
        Ok(code) => code,
        Err(err) => {
            eprintln!("error: {}", render_error(&err));
            ExitCode::from(2)
        }
    }
}

/// The error and its causes as one line, `error` said once: a cause whose text is
/// already in the message is left out (a context that quotes the error it wraps; the
/// libraries' own errors carry their OS error in the message only), and a located
/// diagnostic's own `error: ` after its
/// position (`file:line:col: error: ...`, as `bench dbc check` prints it) is dropped,
/// since the line already starts with `error: `.
fn render_error(err: &anyhow::Error) -> String {
    let mut text = String::new();
    for cause in err.chain() {
        let message = cause.to_string();
        if text.contains(&message) {
            continue;
        }
        if !text.is_empty() {
            text.push_str(": ");
        }
        text.push_str(&message);
    }
    text.replacen(": error: ", ": ", 1)
}
