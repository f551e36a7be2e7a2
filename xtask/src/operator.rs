//! `cargo xtask operator [--scenario FILE] [--port N] [--link-timeout-ms T] [--bind IP]`: the
//! operator station. Starts the local web server of `operator-station` (on 127.0.0.1 unless
//! `--bind` names another address of this machine), prints the URL to open with its session
//! token on stdout (`operator station: http://127.0.0.1:PORT/?token=...`, as Jupyter does), and
//! runs the scenario's machine in real time until interrupted. Recorded sessions are saved into
//! `--record-dir`. docs/station.md says what the station guards against and how.

use std::io::Write as _;
use std::net::{IpAddr, Ipv4Addr};
use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Result, anyhow};
use clap::Parser;
use operator_station::StationSettings;

/// Arguments of `cargo xtask operator`.
#[derive(Debug, Parser)]
pub struct Args {
    /// Scenario whose machine, controller and faults the station runs (its operator script is
    /// not used). Default: scenarios/square/noise.ron (the nominal machine with sensor noise).
    #[arg(long, default_value = "scenarios/square/noise.ron")]
    scenario: PathBuf,
    /// Port; 0 takes any free port (the address printed tells which).
    #[arg(long, default_value_t = 8080)]
    port: u16,
    /// Folder where the page's `save` writes scenario files.
    #[arg(long, default_value = "target/operator")]
    record_dir: PathBuf,
    /// The longest the station holds a command without a message from the page, in
    /// milliseconds, then neutral (the stop on a lost link; 100 to 2000).
    #[arg(long, default_value_t = 200)]
    link_timeout_ms: u64,
    /// The address to listen on. The default, 127.0.0.1, lets only this machine connect; any
    /// other address lets every device that reaches it load the page (the station says what
    /// that exposes when it starts).
    #[arg(long, default_value_t = IpAddr::V4(Ipv4Addr::LOCALHOST))]
    bind: IpAddr,
}

/// Runs the station until the process is interrupted.
pub fn run(args: Args) -> Result<()> {
    let settings = StationSettings {
        link_timeout: Duration::from_millis(args.link_timeout_ms),
        bind: args.bind,
        ..StationSettings::default()
    };
    settings
        .validate()
        .map_err(|e| anyhow!("operator station: {e}"))?;
    let shown = settings.clone();
    let timeout_ms = args.link_timeout_ms;
    operator_station::run_blocking(
        &args.scenario,
        args.port,
        settings,
        args.record_dir,
        |address, url| {
            if let Some(warning) = shown.exposure(address.port()) {
                eprintln!("operator station: {warning}");
            }
            eprintln!(
                "operator station: on {address}; a held command with no message for {timeout_ms} ms goes neutral; Space, Escape or the STOP button is the emergency stop"
            );
            println!("operator station: {url}");
            let _ = std::io::stdout().flush();
        },
    )
    .map_err(|e| anyhow!("operator station ({}): {e}", args.scenario.display()))
}
