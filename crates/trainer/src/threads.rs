//! The size of the rayon thread pool that every parallel loop of the workspace runs on.
//!
//! rayon sizes its global pool from the environment variable `RAYON_NUM_THREADS` when the
//! pool first starts: `0` (or unset) is one thread per core, `n` is `n` threads. Results
//! never depend on it (every episode is seeded by its index and every reduction runs in
//! a fixed order), only the speed does. rayon silently ignores a value that is not a
//! number, and starts whatever count it is given: on a 2-core machine a pool of 1,000
//! threads took 1.5 s to start, one of 5,000 took 16 s, and one of 100,000 did not start
//! within minutes. [`check_rayon_env`] refuses both before the pool starts.
//!
//! # Example
//! ```
//! // Unset, or a count in 0..=MAX_THREADS, is accepted.
//! assert!(trainer::threads::check_value("RAYON_NUM_THREADS", "8").is_ok());
//! let err = trainer::threads::check_value("RAYON_NUM_THREADS", "100000").unwrap_err();
//! assert!(err.to_string().starts_with("environment variable RAYON_NUM_THREADS = \"100000\": at most 1024 threads"));
//! ```

use crate::Error;

/// The largest thread count accepted in `RAYON_NUM_THREADS`.
pub const MAX_THREADS: usize = 1024;

const TOO_MANY: &str = "at most 1024 threads (a pool of tens of thousands of threads takes minutes to start; results do not depend on the count)";
const NOT_A_COUNT: &str =
    "not a thread count: give an integer in 0..=1024 (0: one thread per core), or unset it";
const _: () = assert!(MAX_THREADS == 1024, "the messages state the limit");

/// The environment variables rayon reads for its pool size (`RAYON_RS_NUM_CPUS` is the
/// deprecated older name, read when the first is unset).
const VARIABLES: [&str; 2] = ["RAYON_NUM_THREADS", "RAYON_RS_NUM_CPUS"];

/// Check the pool-size variables rayon reads: each must be unset (or empty), or a count
/// in `0..=MAX_THREADS` (`0`: one thread per core).
///
/// # Errors
/// [`Error::Threads`] naming the variable and its value: not a non-negative integer
/// (rayon would silently use one thread per core), or above [`MAX_THREADS`].
pub fn check_rayon_env() -> Result<(), Error> {
    for name in VARIABLES {
        match std::env::var(name) {
            Ok(value) => check_value(name, &value)?,
            Err(std::env::VarError::NotPresent) => {}
            Err(std::env::VarError::NotUnicode(value)) => {
                return Err(Error::Threads {
                    name,
                    value: value.to_string_lossy().into_owned(),
                    reason: NOT_A_COUNT,
                });
            }
        }
    }
    Ok(())
}

/// Check one value of a pool-size variable `name` (see [`check_rayon_env`]).
///
/// # Errors
/// [`Error::Threads`] unless `value` is an integer in `0..=MAX_THREADS` (surrounding
/// whitespace allowed) or empty (as unset).
pub fn check_value(name: &'static str, value: &str) -> Result<(), Error> {
    let bad = |reason| Error::Threads {
        name,
        value: value.to_owned(),
        reason,
    };
    if value.trim().is_empty() {
        return Ok(()); // as unset
    }
    match value.trim().parse::<u128>() {
        Ok(n) if n <= MAX_THREADS as u128 => Ok(()),
        Ok(_) => Err(bad(TOO_MANY)),
        Err(_) => Err(bad(NOT_A_COUNT)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_up_to_the_limit_are_accepted_and_the_rest_named() {
        for ok in ["0", "1", "2", " 16 ", "1024", "", " "] {
            assert!(check_value("RAYON_NUM_THREADS", ok).is_ok(), "{ok:?}");
        }
        let cases = [
            ("1025", TOO_MANY),
            ("100000", TOO_MANY),
            ("99999999999999999999999999", TOO_MANY),
            ("-1", NOT_A_COUNT),
            ("4.0", NOT_A_COUNT),
            ("all", NOT_A_COUNT),
        ];
        for (value, reason) in cases {
            let message = check_value("RAYON_RS_NUM_CPUS", value)
                .expect_err(value)
                .to_string();
            assert_eq!(
                message,
                format!("environment variable RAYON_RS_NUM_CPUS = {value:?}: {reason}")
            );
        }
    }
}
