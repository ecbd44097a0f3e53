//! The argument handling the eval examples share: errors exit 2 with a message naming the
//! argument, `-h` / `--help` prints the usage.

/// Any error of an example.
pub type BoxError = Box<dyn std::error::Error + Send + Sync>;

/// Runs `run`; an error is printed as `error: ...` and exits with status 2.
pub fn exit_on_error(run: impl FnOnce() -> Result<(), BoxError>) {
    if let Err(e) = run() {
        eprintln!("error: {e}");
        std::process::exit(2);
    }
}

/// Whether the arguments ask for help (`-h` or `--help`); if so, prints `usage`.
pub fn help(args: &[String], usage: &str) -> bool {
    let asked = args.iter().skip(1).any(|a| a == "-h" || a == "--help");
    if asked {
        println!("{usage}");
    }
    asked
}

/// The `k`-th argument as a count, `default` if absent.
pub fn count(args: &[String], k: usize, name: &str, default: usize) -> Result<usize, BoxError> {
    args.get(k).map_or(Ok(default), |s| {
        s.parse()
            .map_err(|e| format!("{name} must be a non-negative integer, got {s:?} ({e})").into())
    })
}

/// The command line `args` (program name first) of an example whose first argument is a
/// config: `None` if `-h` or `--help` was asked for (the usage is printed), else the
/// config's path and the arguments. A missing config is the usage as an error, and more
/// than `max` arguments after the program name name the first extra one.
pub fn config_args(
    args: Vec<String>,
    usage: &str,
    max: usize,
) -> Result<Option<(std::path::PathBuf, Vec<String>)>, BoxError> {
    if help(&args, usage) {
        return Ok(None);
    }
    let path = std::path::PathBuf::from(args.get(1).ok_or(usage)?);
    if let Some(extra) = args.get(max + 1) {
        return Err(format!("unexpected argument {extra:?}; {usage}").into());
    }
    Ok(Some((path, args)))
}
