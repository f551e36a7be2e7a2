//! `cargo xtask operator [--scenario FILE] [--port N]`: the operator station. Starts the local
//! web server of `operator-station` on 127.0.0.1, prints its address on stdout
//! (`operator station: http://127.0.0.1:PORT/`), and runs the scenario's machine in real time
//! until interrupted. Recorded sessions are saved into `--record-dir`.

use std::io::Write as _;
use std::path::PathBuf;

use anyhow::{Result, anyhow};
use clap::Parser;

/// Arguments of `cargo xtask operator`.
#[derive(Debug, Parser)]
pub struct Args {
    /// Scenario whose machine, controller and faults the station runs (its operator script is
    /// not used). Default: scenarios/square/noise.ron (the nominal machine with sensor noise).
    #[arg(long, default_value = "scenarios/square/noise.ron")]
    scenario: PathBuf,
    /// Port on 127.0.0.1; 0 takes any free port (the address printed tells which).
    #[arg(long, default_value_t = 8080)]
    port: u16,
    /// Folder where the page's `save` writes scenario files.
    #[arg(long, default_value = "target/operator")]
    record_dir: PathBuf,
}

/// Runs the station until the process is interrupted.
pub fn run(args: Args) -> Result<()> {
    operator_station::run_blocking(&args.scenario, args.port, args.record_dir, |address| {
        println!("operator station: http://{address}/");
        let _ = std::io::stdout().flush();
    })
    .map_err(|e| anyhow!("operator station ({}): {e}", args.scenario.display()))
}
