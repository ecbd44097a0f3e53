//! Full-size Table I (or the whole paper with `--paper`) from the embedded defaults, e.g.
//! `cargo run --release -p eval --example table1 -- [--paper] [--config FILE] [OUT_DIR]`.
//! Prints progress stage by stage on stderr and the table and the time breakdown on
//! stdout (the `cargo xtask reproduce-table1` command does the same with a progress bar).

use std::path::PathBuf;
use std::process::ExitCode;

fn main() -> ExitCode {
    let mut paper = false;
    let mut config = None;
    let mut out = PathBuf::from("results");
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--paper" => paper = true,
            "--config" => config = args.next().map(PathBuf::from),
            other => out = PathBuf::from(other),
        }
    }
    let cfg = match config {
        Some(p) => eval::Table1Config::load(&p),
        None => eval::Table1Config::embedded(),
    };
    let cfg = match cfg {
        Ok(c) => c,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    let mut progress = |p: eval::Progress| {
        if let eval::Progress::Finish { label, seconds, .. } = p {
            eprintln!("{label}: {seconds:.2} s");
        }
    };
    let run = if paper {
        eval::reproduce_paper(&cfg, &out, &mut progress)
    } else {
        eval::reproduce_table1(&cfg, &out, &mut progress)
    };
    match run {
        Ok(r) => {
            println!("{}", r.table1.markdown());
            if let Some(a) = &r.ablations {
                println!("{}", a.markdown());
            }
            println!("{}", r.timing.summary());
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
