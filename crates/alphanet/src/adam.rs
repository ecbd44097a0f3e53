//! Adam (Kingma & Ba 2015, Algorithm 1), the optimiser of the paper's Algorithm 1, on a
//! flat parameter slice.
//!
//! With gradient `g_t` at step `t = 1, 2, ...`:
//!
//! ```text
//! m_t = beta1 m_{t-1} + (1 - beta1) g_t
//! v_t = beta2 v_{t-1} + (1 - beta2) g_t^2
//! theta_t = theta_{t-1} - lr * (m_t / (1 - beta1^t)) / (sqrt(v_t / (1 - beta2^t)) + eps)
//! ```
//!
//! The whole state (hyperparameters, `t`, `m`, `v`) is serialisable (serde, or
//! [`Adam::save_json`]); restoring it and continuing gives bit-identical steps.

use serde::{Deserialize, Serialize};

use crate::error::{AlphaNetError, Result, check_finite, check_len};
use crate::persist::AdamRecord;

/// Adam hyperparameters. Defaults: `lr = 1e-3` (DESIGN 3), `beta1 = 0.9`,
/// `beta2 = 0.999`, `eps = 1e-8`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AdamConfig {
    /// Learning rate, finite and positive.
    pub lr: f64,
    /// First-moment decay, in `[0, 1)`.
    pub beta1: f64,
    /// Second-moment decay, in `[0, 1)`.
    pub beta2: f64,
    /// Denominator guard, finite and positive.
    pub eps: f64,
}

impl Default for AdamConfig {
    fn default() -> Self {
        Self {
            lr: 1e-3,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
        }
    }
}

impl AdamConfig {
    /// Checks every hyperparameter's range.
    ///
    /// # Errors
    /// [`AlphaNetError::InvalidAdamSetting`] naming the first field out of range.
    pub fn validate(&self) -> Result<()> {
        let bad = |field, requirement, value| {
            Err(AlphaNetError::InvalidAdamSetting {
                field,
                requirement,
                value,
            })
        };
        if !(self.lr.is_finite() && self.lr > 0.0) {
            return bad("lr", "finite and positive", self.lr);
        }
        if !(0.0..1.0).contains(&self.beta1) {
            return bad("beta1", "in [0, 1)", self.beta1);
        }
        if !(0.0..1.0).contains(&self.beta2) {
            return bad("beta2", "in [0, 1)", self.beta2);
        }
        if !(self.eps.is_finite() && self.eps > 0.0) {
            return bad("eps", "finite and positive", self.eps);
        }
        Ok(())
    }
}

/// Adam state for a flat parameter vector of fixed length.
///
/// Serde (de)serialises it as the record [`Adam::save_json`] writes (with `format` and
/// `format_version`), validated on the way in.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "AdamRecord", into = "AdamRecord")]
pub struct Adam {
    config: AdamConfig,
    t: u64,
    m: Vec<f64>,
    v: Vec<f64>,
}

impl Adam {
    /// Fresh state (`t = 0`, zero moments) for `num_params` parameters.
    ///
    /// # Errors
    /// [`AlphaNetError::InvalidAdamSetting`] if a hyperparameter is out of range.
    ///
    /// # Example
    /// ```
    /// use alphanet::{Adam, AdamConfig};
    /// let mut adam = Adam::new(1, AdamConfig { lr: 0.1, ..AdamConfig::default() })?;
    /// let mut theta = [1.0];
    /// adam.step(&mut theta, &[2.0])?; // the first step moves by lr * sign(g)
    /// assert!((theta[0] - 0.9).abs() < 1e-8);
    /// assert_eq!(adam.steps(), 1);
    /// # Ok::<(), alphanet::AlphaNetError>(())
    /// ```
    pub fn new(num_params: usize, config: AdamConfig) -> Result<Self> {
        config.validate()?;
        Ok(Self {
            config,
            t: 0,
            m: vec![0.0; num_params],
            v: vec![0.0; num_params],
        })
    }

    /// State restored from its parts (step count `t`, moments `m`, `v`).
    ///
    /// # Errors
    /// [`AlphaNetError::InvalidAdamSetting`] for a bad hyperparameter,
    /// [`AlphaNetError::LengthMismatch`] if `m` and `v` differ in length,
    /// [`AlphaNetError::NonFinite`] for a non-finite moment, and
    /// [`AlphaNetError::InvalidAdamSetting`] (`field = "v"`) for a negative second moment.
    ///
    /// # Example
    /// ```
    /// use alphanet::{Adam, AdamConfig};
    /// let adam = Adam::from_state(AdamConfig::default(), 3, vec![0.1, -0.2], vec![0.01, 0.04])?;
    /// assert_eq!((adam.steps(), adam.num_params()), (3, 2));
    /// # Ok::<(), alphanet::AlphaNetError>(())
    /// ```
    pub fn from_state(config: AdamConfig, t: u64, m: Vec<f64>, v: Vec<f64>) -> Result<Self> {
        config.validate()?;
        check_len("v", m.len(), v.len())?;
        check_finite("m", &m)?;
        check_finite("v", &v)?;
        if let Some(&value) = v.iter().find(|&&x| x < 0.0) {
            return Err(AlphaNetError::InvalidAdamSetting {
                field: "v",
                requirement: "non-negative",
                value,
            });
        }
        Ok(Self { config, t, m, v })
    }

    /// One Adam step: updates `params` in place from `grad` and advances `t`.
    /// Allocation-free.
    ///
    /// # Errors
    /// [`AlphaNetError::LengthMismatch`] if `params` or `grad` does not have
    /// [`Adam::num_params`] entries, [`AlphaNetError::NonFinite`] for a NaN/infinite
    /// gradient entry. On error neither `params` nor the state changes.
    pub fn step(&mut self, params: &mut [f64], grad: &[f64]) -> Result<()> {
        check_len("params", self.m.len(), params.len())?;
        check_len("grad", self.m.len(), grad.len())?;
        check_finite("grad", grad)?;
        self.t += 1;
        let AdamConfig {
            lr,
            beta1,
            beta2,
            eps,
        } = self.config;
        // t is far below 2^53 in any run, so the conversion is exact.
        let t = self.t as f64;
        let bc1 = 1.0 - beta1.powf(t);
        let bc2 = 1.0 - beta2.powf(t);
        for (((theta, &g), m), v) in params
            .iter_mut()
            .zip(grad)
            .zip(self.m.iter_mut())
            .zip(self.v.iter_mut())
        {
            *m = beta1 * *m + (1.0 - beta1) * g;
            *v = beta2 * *v + (1.0 - beta2) * g * g;
            let m_hat = *m / bc1;
            let v_hat = *v / bc2;
            *theta -= lr * m_hat / (v_hat.sqrt() + eps);
        }
        Ok(())
    }

    /// Number of steps taken so far (`t`).
    #[must_use]
    pub fn steps(&self) -> u64 {
        self.t
    }

    /// Length of the parameter vector this state is for.
    #[must_use]
    pub fn num_params(&self) -> usize {
        self.m.len()
    }

    /// The hyperparameters.
    #[must_use]
    pub fn config(&self) -> &AdamConfig {
        &self.config
    }

    /// Changes the learning rate (for a schedule); the moments are kept.
    ///
    /// # Errors
    /// [`AlphaNetError::InvalidAdamSetting`] if `lr` is not finite and positive.
    pub fn set_lr(&mut self, lr: f64) -> Result<()> {
        AdamConfig { lr, ..self.config }.validate()?;
        self.config.lr = lr;
        Ok(())
    }

    /// First-moment estimate `m_t`.
    #[must_use]
    pub fn first_moment(&self) -> &[f64] {
        &self.m
    }

    /// Second-moment estimate `v_t`.
    #[must_use]
    pub fn second_moment(&self) -> &[f64] {
        &self.v
    }

    pub(crate) fn into_parts(self) -> (AdamConfig, u64, Vec<f64>, Vec<f64>) {
        (self.config, self.t, self.m, self.v)
    }
}
