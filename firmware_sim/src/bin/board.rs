//! `trackletmapper-board`: the host-native coprocessor board on 127.0.0.1.
//!
//! ```text
//! trackletmapper-board [--port P] [--baud B] [--flip R] [--drop R] [--dup R] [--seed S]
//! ```
//! Rates apply to both directions. Prints `listening on 127.0.0.1:PORT` once ready
//! (port 0 picks a free port) and serves connections until killed.

use std::net::TcpListener;
use std::process::ExitCode;

use trackletmapper_firmware::board::{serve, BoardConfig, Faults};

fn parse<T: std::str::FromStr>(flag: &str, value: Option<String>) -> Result<T, String> {
    let v = value.ok_or_else(|| format!("{flag} needs a value"))?;
    v.parse().map_err(|_| format!("{flag}: cannot parse {v:?}"))
}

fn run() -> Result<(), String> {
    let mut port: u16 = 0;
    let mut config = BoardConfig::default();
    let mut faults = Faults::NONE;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--port" => port = parse(&a, args.next())?,
            "--baud" => config.baud = parse(&a, args.next())?,
            "--flip" => faults.flip = parse(&a, args.next())?,
            "--drop" => faults.drop = parse(&a, args.next())?,
            "--dup" => faults.dup = parse(&a, args.next())?,
            "--seed" => config.seed = parse(&a, args.next())?,
            "-h" | "--help" => {
                println!(
                    "trackletmapper-board [--port P] [--baud B] [--flip R] [--drop R] [--dup R] [--seed S]"
                );
                return Ok(());
            }
            other => return Err(format!("unknown argument {other:?} (try --help)")),
        }
    }
    config.to_firmware = faults;
    config.to_host = faults;
    let listener = TcpListener::bind(("127.0.0.1", port))
        .map_err(|e| format!("bind 127.0.0.1:{port}: {e}"))?;
    let addr = listener.local_addr().map_err(|e| e.to_string())?;
    println!("listening on {addr}");
    serve(listener, config, None).map_err(|e| e.to_string())?;
    Ok(())
}

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("trackletmapper-board: {e}");
            ExitCode::FAILURE
        }
    }
}
