//! `cargo xtask`: the project's command line.
//!
//! Each subcommand lives in its own module; bad flags or files print a message on stderr
//! and exit with status 2.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod benchmark;
mod evaluate;
mod gradcheck;
mod optimize;
mod qp;
mod reproduce;
mod simulate;
mod train;
mod util;

#[derive(Parser)]
#[command(
    name = "xtask",
    about = "Learning differentiable safety-critical control"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Reproduce Table I: train, evaluate, write reports and Figures 1-4.
    ReproduceTable1(reproduce::ReproduceTable1Args),
    /// Reproduce the paper: Table I, both ablations, Figures 1-5.
    ReproducePaper(reproduce::ReproducePaperArgs),
    /// Evaluate a trained alpha-net on a scenario config's test set.
    Eval(evaluate::EvalArgs),
    /// Solve and differentiate one dense QP given as JSON.
    Qp(qp::QpArgs),
    /// Train the alpha-net (Algorithm 1); writes model, checkpoint, log and config.
    Train(train::TrainArgs),
    /// Check the BPTT gradient against central finite differences.
    Gradcheck(gradcheck::GradcheckArgs),
    /// Simulate one test-time episode to CSV.
    Simulate(simulate::SimulateArgs),
    /// The global per-episode optimum of the poles for one episode, to JSON.
    OptimizePoles(optimize::OptimizeArgs),
    /// The benchmark beyond the paper: scenarios where learned gains should matter.
    Benchmark(benchmark::BenchmarkArgs),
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
    // Before any parallel loop starts rayon's pool from the environment.
    if let Err(e) = trainer::threads::check_rayon_env() {
        return util::fail(e);
    }
    match cli.command {
        Command::ReproduceTable1(args) => reproduce::run_table1(&args),
        Command::ReproducePaper(args) => reproduce::run_paper(&args),
        Command::Eval(args) => evaluate::run(&args),
        Command::Qp(args) => qp::run(&args),
        Command::Train(args) => train::run(&args),
        Command::Gradcheck(args) => gradcheck::run(&args),
        Command::Simulate(args) => simulate::run(&args),
        Command::OptimizePoles(args) => optimize::run(&args),
        Command::Benchmark(args) => benchmark::run(&args),
    }
}
