//! The optional box limits `u_min <= u <= u_max` of `ecbf_qp` and `ecbf_qp_vjp`.
//!
//! Each side is `None` (no limit: `-inf` resp. `+inf` on every coordinate), one vector
//! `(d,)` shared by every instance, or one row per instance `(B, d)`. Entries may be
//! infinite for a missing side of one coordinate; NaN, `u_min = +inf`, `u_max = -inf` and
//! `u_min > u_max` are refused with a `ValueError` naming the argument and the entry.
//! `u_min_i = u_max_i` fixes `u_i`.

use diffqp::{InputLimits, QpError};
use pyo3::prelude::*;

use crate::args::{self, Input, value_error};

/// How a limit argument was given.
#[derive(Clone, Copy, PartialEq, Eq)]
pub(crate) enum Given {
    /// `None`.
    Absent,
    /// `(d,)`, shared by the batch.
    Shared,
    /// `(B, d)`.
    PerInstance,
}

/// The checked limits of a batch.
pub(crate) struct Limits {
    /// How `u_min` and `u_max` were given.
    pub(crate) given: (Given, Given),
    /// Empty without limits, one entry if both sides are shared or absent, else `B`.
    per: Vec<InputLimits>,
}

impl Limits {
    /// Whether any limit was given.
    pub(crate) fn any(&self) -> bool {
        !self.per.is_empty()
    }

    /// The limits of instance `i`, if there are limits.
    pub(crate) fn of(&self, i: usize) -> Option<&InputLimits> {
        match self.per.len() {
            0 => None,
            1 => self.per.first(),
            _ => self.per.get(i),
        }
    }

    /// Check `u_min` and `u_max` (each `None` or an array) for `n` instances of `d` inputs.
    ///
    /// # Errors
    /// `TypeError` for a non-array, `ValueError` for a wrong dtype or shape, a NaN,
    /// `u_min = +inf`, `u_max = -inf` or `u_min > u_max`, naming the argument and entry.
    pub(crate) fn new(
        u_min: Option<&Bound<'_, PyAny>>,
        u_max: Option<&Bound<'_, PyAny>>,
        n: usize,
        d: usize,
    ) -> PyResult<Self> {
        let lo = side(u_min, "u_min", n, d)?;
        let hi = side(u_max, "u_max", n, d)?;
        if let Some(lo) = &lo {
            refuse(lo, f64::INFINITY, "a lower limit must be below +inf")?;
        }
        if let Some(hi) = &hi {
            refuse(hi, f64::NEG_INFINITY, "an upper limit must be above -inf")?;
        }
        let given = (given(lo.as_ref()), given(hi.as_ref()));
        let count = match given {
            (Given::Absent, Given::Absent) => 0,
            (Given::PerInstance, _) | (_, Given::PerInstance) => n,
            _ => 1,
        };
        let lo_values = lo.as_ref().map(Input::values).transpose()?;
        let hi_values = hi.as_ref().map(Input::values).transpose()?;
        let row = |values: Option<&[f64]>, i: usize, g: Given, fill: f64| -> Vec<f64> {
            match (values, g) {
                (Some(v), Given::PerInstance) => v[i * d..(i + 1) * d].to_vec(),
                (Some(v), _) => v[..d].to_vec(),
                (None, _) => vec![fill; d],
            }
        };
        let mut per = Vec::with_capacity(count);
        for i in 0..count {
            let l = row(lo_values, i, given.0, f64::NEG_INFINITY);
            let h = row(hi_values, i, given.1, f64::INFINITY);
            match InputLimits::new(&l, &h) {
                Ok(lim) => per.push(lim),
                Err(QpError::InvalidLimits { index, .. }) => {
                    let name = |input: &Option<Input<'_>>, g: Given| match input {
                        Some(x) if g == Given::PerInstance => x.entry(i * d + index),
                        Some(x) => x.entry(index),
                        None => String::new(),
                    };
                    return Err(value_error(format!(
                        "{} = {} > {} = {}: every lower limit must be at most its upper limit",
                        name(&lo, given.0),
                        l[index],
                        name(&hi, given.1),
                        h[index]
                    )));
                }
                Err(e) => return Err(value_error(format!("u_min, u_max: {e}"))),
            }
        }
        Ok(Self { given, per })
    }
}

fn given(input: Option<&Input<'_>>) -> Given {
    match input.map(|x| x.shape().len()) {
        None => Given::Absent,
        Some(1) => Given::Shared,
        Some(_) => Given::PerInstance,
    }
}

/// One side: `None`, `(d,)` or `(B, d)`.
fn side<'py>(
    obj: Option<&Bound<'py, PyAny>>,
    name: &'static str,
    n: usize,
    d: usize,
) -> PyResult<Option<Input<'py>>> {
    let Some(obj) = obj.filter(|o| !o.is_none()) else {
        return Ok(None);
    };
    let input = match args::ndim(obj) {
        Some(1) => {
            let x = Input::new_extended(obj, name, &["d"])?;
            x.expect_shape(&[d], &["d"], "from u_perf")?;
            x
        }
        Some(2) | None => {
            let x = Input::new_extended(obj, name, &["B", "d"])?;
            x.expect_shape(&[n, d], &["B", "d"], "from u_perf")?;
            x
        }
        Some(k) => {
            return Err(value_error(format!(
                "{name} must have shape (d,) = ({d},) or (B, d) = ({n}, {d}), got {k} axes"
            )));
        }
    };
    Ok(Some(input))
}

/// `ValueError` for the first entry equal to `bad`.
fn refuse(input: &Input<'_>, bad: f64, why: &str) -> PyResult<()> {
    match input.values()?.iter().position(|&v| v == bad) {
        None => Ok(()),
        Some(flat) => Err(value_error(format!(
            "{} = {bad} is invalid: {why}",
            input.entry(flat)
        ))),
    }
}
