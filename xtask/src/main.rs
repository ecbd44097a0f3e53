//! `cargo xtask`: the project's command line.
//!
//! Each subcommand lives in its own module; bad flags or files print a message on stderr
//! and exit with status 2.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod qp;

#[derive(Parser)]
#[command(name = "xtask", about = "Learning differentiable safety-critical control")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Solve and differentiate one dense QP given as JSON (DESIGN 5).
    Qp(qp::QpArgs),
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            let _ = e.print();
            return if e.use_stderr() {
                ExitCode::from(2)
            } else {
                ExitCode::SUCCESS
            };
        }
    };
    match cli.command {
        Command::Qp(args) => qp::run(&args),
    }
}
