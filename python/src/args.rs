//! Argument checking and array conversion at the Python boundary.
//!
//! Inputs are NumPy arrays of dtype `float64`; C-contiguous, aligned arrays are read in
//! place, every other layout (Fortran order, strided views, misaligned buffers) is copied
//! once into C order by `numpy.require`. Anything that is not a NumPy array raises
//! `TypeError`; a wrong dtype, a wrong shape, an empty axis or a NaN/infinite entry raises
//! `ValueError`, and every message names the argument and the offending value.

use numpy::{
    PyArray1, PyArrayDescrMethods, PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArray,
    PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;

/// A `ValueError` with `message`.
pub(crate) fn value_error(message: impl Into<String>) -> PyErr {
    PyValueError::new_err(message.into())
}

/// A read-only `float64` input array in C order.
pub(crate) struct Input<'py> {
    name: &'static str,
    shape: Vec<usize>,
    array: PyReadonlyArrayDyn<'py, f64>,
}

impl<'py> Input<'py> {
    /// `obj` as a `float64` array whose axes are named `axes` (e.g. `["B", "m", "d"]`), with
    /// finite entries only.
    ///
    /// # Errors
    /// `TypeError` if `obj` is not a NumPy array; `ValueError` for another dtype, another
    /// number of axes or a NaN or infinite entry.
    pub(crate) fn new(
        obj: &Bound<'py, PyAny>,
        name: &'static str,
        axes: &[&str],
    ) -> PyResult<Self> {
        let input = Self::read(obj, name, axes)?;
        input.check(f64::is_finite, "is not finite")?;
        Ok(input)
    }

    /// As [`Input::new`], but infinite entries are accepted (NaN is not): for limits, where
    /// `-inf`/`+inf` stands for a missing side.
    ///
    /// # Errors
    /// As [`Input::new`], for a NaN entry.
    pub(crate) fn new_extended(
        obj: &Bound<'py, PyAny>,
        name: &'static str,
        axes: &[&str],
    ) -> PyResult<Self> {
        let input = Self::read(obj, name, axes)?;
        input.check(|v| !v.is_nan(), "is NaN")?;
        Ok(input)
    }

    fn read(obj: &Bound<'py, PyAny>, name: &'static str, axes: &[&str]) -> PyResult<Self> {
        let untyped = obj.cast::<PyUntypedArray>().map_err(|_| {
            PyTypeError::new_err(format!(
                "{name} must be a numpy.ndarray of float64 with shape {}, got {}",
                axes_text(axes),
                type_name(obj)
            ))
        })?;
        let dtype = untyped.dtype();
        if !dtype.is_equiv_to(&numpy::dtype::<f64>(obj.py())) {
            return Err(value_error(format!(
                "{name} must have dtype float64, got {}",
                dtype.str()?
            )));
        }
        if untyped.ndim() != axes.len() {
            return Err(value_error(format!(
                "{name} must have shape {} ({} axes), got shape {}",
                axes_text(axes),
                axes.len(),
                shape_text(untyped.shape())
            )));
        }
        let shape = untyped.shape().to_vec();
        let typed = obj.cast::<PyArrayDyn<f64>>()?;
        let in_place = typed.is_c_contiguous()
            && typed
                .try_readonly()
                .is_ok_and(|view| view.as_slice().is_ok());
        let typed = if in_place {
            typed.clone()
        } else {
            obj.py()
                .import("numpy")?
                .getattr("require")?
                .call1((obj, obj.py().None(), "CA"))?
                .cast_into::<PyArrayDyn<f64>>()?
        };
        let array = typed
            .try_readonly()
            .map_err(|e| value_error(format!("{name} cannot be read: {e}")))?;
        Ok(Self { name, shape, array })
    }

    /// The argument's name.
    pub(crate) fn name(&self) -> &'static str {
        self.name
    }

    /// The shape.
    pub(crate) fn shape(&self) -> &[usize] {
        &self.shape
    }

    /// The entries in C order.
    pub(crate) fn values(&self) -> PyResult<&[f64]> {
        self.array
            .as_slice()
            .map_err(|e| value_error(format!("{} cannot be read: {e}", self.name)))
    }

    /// `ValueError` naming the first entry (in C order) for which `ok` fails, by its
    /// multi-index: `A[1, 0, 1] is not finite: NaN`.
    fn check(&self, ok: impl Fn(f64) -> bool, what: &str) -> PyResult<()> {
        match self.values()?.iter().position(|&v| !ok(v)) {
            None => Ok(()),
            Some(flat) => Err(value_error(format!(
                "{} {what}: {}",
                self.entry(flat),
                self.values()?[flat]
            ))),
        }
    }

    /// `A[1, 0, 1]`: the entry at C-order position `flat`, for messages.
    pub(crate) fn entry(&self, flat: usize) -> String {
        let mut index = vec![0; self.shape.len()];
        let mut rest = flat;
        for (i, n) in index.iter_mut().zip(&self.shape).rev() {
            *i = rest % n;
            rest /= n;
        }
        let joined: Vec<String> = index.iter().map(usize::to_string).collect();
        format!("{}[{}]", self.name, joined.join(", "))
    }

    /// `ValueError` unless the shape is `expected`; `why` says where `expected` comes from.
    pub(crate) fn expect_shape(
        &self,
        expected: &[usize],
        axes: &[&str],
        why: &str,
    ) -> PyResult<()> {
        if self.shape == expected {
            Ok(())
        } else {
            Err(value_error(format!(
                "{} has shape {}, expected {} = {} {why}",
                self.name,
                shape_text(&self.shape),
                axes_text(axes),
                shape_text(expected)
            )))
        }
    }

    /// `ValueError` if axis `axis` (named `axis_name`) is empty.
    pub(crate) fn expect_nonempty(&self, axis: usize, axis_name: &str, what: &str) -> PyResult<()> {
        if self.shape[axis] > 0 {
            Ok(())
        } else {
            Err(value_error(format!(
                "{} has shape {}: {what} ({axis_name} = 0)",
                self.name,
                shape_text(&self.shape)
            )))
        }
    }
}

/// The `zeta` argument: `None` (the hard QP) or a slack weight.
///
/// # Errors
/// As [`fallback_zeta`].
pub(crate) fn zeta(obj: &Bound<'_, PyAny>) -> PyResult<Option<f64>> {
    if obj.is_none() {
        Ok(None)
    } else {
        slack_weight("zeta", obj).map(Some)
    }
}

/// The `fallback_zeta` argument: a slack weight.
///
/// # Errors
/// `TypeError` for a non-number, `ValueError` unless finite and positive.
pub(crate) fn fallback_zeta(obj: &Bound<'_, PyAny>) -> PyResult<f64> {
    slack_weight("fallback_zeta", obj)
}

fn slack_weight(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<f64> {
    let value: f64 = obj.extract().map_err(|_| {
        PyTypeError::new_err(format!("{name} must be a float, got {}", type_name(obj)))
    })?;
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(value_error(format!(
            "{name} = {value} is invalid: the slack weight must be finite and positive"
        )))
    }
}

/// A new NumPy array of `shape` holding `values` (C order, `values.len()` = product of
/// `shape`), without copying them.
pub(crate) fn output<'py, T: numpy::Element>(
    py: Python<'py>,
    values: Vec<T>,
    shape: &[usize],
) -> PyResult<Bound<'py, PyArrayDyn<T>>> {
    PyArray1::from_vec(py, values).reshape(shape)
}

/// The number of axes of `obj` if it is a NumPy array.
pub(crate) fn ndim(obj: &Bound<'_, PyAny>) -> Option<usize> {
    obj.cast::<PyUntypedArray>().ok().map(|a| a.ndim())
}

/// `(4, 2)`, or `(4,)` for one axis.
pub(crate) fn shape_text(shape: &[usize]) -> String {
    let parts: Vec<String> = shape.iter().map(usize::to_string).collect();
    tuple_text(&parts)
}

/// `(B, m, d)`.
fn axes_text(axes: &[&str]) -> String {
    let parts: Vec<String> = axes.iter().map(|s| s.to_string()).collect();
    tuple_text(&parts)
}

fn tuple_text(parts: &[String]) -> String {
    match parts {
        [one] => format!("({one},)"),
        _ => format!("({})", parts.join(", ")),
    }
}

/// The Python type name of `obj`, for messages.
fn type_name(obj: &Bound<'_, PyAny>) -> String {
    obj.get_type().name().map_or_else(
        |_| "an object of unknown type".to_owned(),
        |n| n.to_string(),
    )
}
