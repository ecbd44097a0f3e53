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
//!
//! A step cannot corrupt the state: it is computed entry by entry **without writing**,
//! and only if every new `m_t`, `v_t` and `theta_t` is finite (and `t` does not overflow
//! `u64`) is it computed again, identically, and committed. Otherwise it is refused with
//! [`AlphaNetError::DivergingStep`] (or [`AlphaNetError::StepCounterOverflow`]) and
//! nothing changed, so a trainer never saves a checkpoint of NaNs.

use serde::{Deserialize, Serialize, Serializer};

use crate::error::{AlphaNetError, Result, check_finite, check_len, check_limit};
use crate::limits::MAX_PARAMS;
use crate::persist::{AdamRecord, AdamRecordRef};

/// Adam hyperparameters. Defaults: `lr = 1e-3` (the project's default training rate),
/// `beta1 = 0.9`, `beta2 = 0.999`, `eps = 1e-8` (Kingma & Ba's).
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
/// Serde (de)serialises it as the payload [`Adam::save_json`] writes,
/// `{"lr", "beta1", "beta2", "eps", "t", "m", "v"}`, validated on the way in (a legacy
/// version-1 record with `format` / `format_version` tags is accepted too). Its moments
/// are always finite: the constructors check them and a step that would break this is
/// refused.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(try_from = "AdamRecord")]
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
    /// [`AlphaNetError::InvalidAdamSetting`] if a hyperparameter is out of range,
    /// [`AlphaNetError::TooLarge`] if `num_params` exceeds
    /// [`MAX_PARAMS`].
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
        check_limit(|| "num_params".into(), num_params, MAX_PARAMS)?;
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
    /// [`AlphaNetError::TooLarge`] for more than [`MAX_PARAMS`] entries,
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
        check_limit(|| "m.len()".into(), m.len(), MAX_PARAMS)?;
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
    /// Allocation-free (two passes over the parameters: check, then commit).
    ///
    /// # Errors
    /// [`AlphaNetError::LengthMismatch`] if `params` or `grad` does not have
    /// [`Adam::num_params`] entries, [`AlphaNetError::NonFinite`] for a NaN/infinite
    /// gradient entry, [`AlphaNetError::StepCounterOverflow`] at `t = u64::MAX`,
    /// [`AlphaNetError::DivergingStep`] if a new moment or parameter would not be finite
    /// (a huge learning rate or gradient, or a parameter that already is not finite). On
    /// error neither `params` nor the state changes.
    pub fn step(&mut self, params: &mut [f64], grad: &[f64]) -> Result<()> {
        let (t, rule) = self.next_rule(params, grad)?;
        // Nothing is written unless every new value is finite: a branch-free pass that
        // vectorises, and only on failure a second one that names the first bad entry.
        let finite = params.iter().zip(grad).zip(&self.m).zip(&self.v).fold(
            true,
            |ok, (((&theta, &g), &m), &v)| {
                let (m, v, theta) = rule.apply(theta, g, m, v);
                ok & (m.is_finite() & v.is_finite() & theta.is_finite())
            },
        );
        if !finite {
            return Err(self.first_diverging(&rule, params, grad));
        }
        for (((theta, &g), m), v) in params
            .iter_mut()
            .zip(grad)
            .zip(self.m.iter_mut())
            .zip(self.v.iter_mut())
        {
            (*m, *v, *theta) = rule.apply(*theta, g, *m, *v);
        }
        self.t = t;
        Ok(())
    }

    /// The step of [`Adam::step`] taken on copies: writes the stepped parameters into
    /// `params_out` and returns the stepped state, leaving `self` and `params` as they
    /// are. One pass over the parameters, so a caller that keeps the old state until the
    /// step is accepted (a trainer that validates the stepped net first) pays no second
    /// pass and no copy. The result is bit for bit the one of [`Adam::step`].
    ///
    /// # Errors
    /// Those of [`Adam::step`], and [`AlphaNetError::LengthMismatch`] for `params_out`.
    ///
    /// # Example
    /// ```
    /// use alphanet::{Adam, AdamConfig};
    /// let adam = Adam::new(1, AdamConfig { lr: 0.1, ..AdamConfig::default() })?;
    /// let mut theta = [0.0];
    /// let next = adam.stepped(&[1.0], &[2.0], &mut theta)?;
    /// assert!((theta[0] - 0.9).abs() < 1e-8);
    /// assert_eq!((adam.steps(), next.steps()), (0, 1));
    /// # Ok::<(), alphanet::AlphaNetError>(())
    /// ```
    pub fn stepped(&self, params: &[f64], grad: &[f64], params_out: &mut [f64]) -> Result<Self> {
        check_len("params_out", self.m.len(), params_out.len())?;
        let (t, rule) = self.next_rule(params, grad)?;
        let n = self.m.len();
        let (mut m_out, mut v_out) = (vec![0.0; n], vec![0.0; n]);
        // Re-sliced to `n` so that the loop has no bounds checks and vectorises.
        let (params, grad, params_out) = (&params[..n], &grad[..n], &mut params_out[..n]);
        let (m_in, v_in) = (&self.m[..n], &self.v[..n]);
        let mut finite = true;
        for i in 0..n {
            let (m, v, theta) = rule.apply(params[i], grad[i], m_in[i], v_in[i]);
            (m_out[i], v_out[i], params_out[i]) = (m, v, theta);
            finite &= m.is_finite() & v.is_finite() & theta.is_finite();
        }
        if !finite {
            return Err(self.first_diverging(&rule, params, grad));
        }
        Ok(Self {
            config: self.config,
            t,
            m: m_out,
            v: v_out,
        })
    }

    /// The checks shared by [`Adam::step`] and [`Adam::stepped`] (lengths, a finite
    /// gradient, a step counter that can advance), and the next step count and its rule.
    fn next_rule(&self, params: &[f64], grad: &[f64]) -> Result<(u64, StepRule)> {
        check_len("params", self.m.len(), params.len())?;
        check_len("grad", self.m.len(), grad.len())?;
        check_finite("grad", grad)?;
        let t = self
            .t
            .checked_add(1)
            .ok_or(AlphaNetError::StepCounterOverflow(self.t))?;
        Ok((t, StepRule::new(&self.config, t)))
    }

    /// The error naming the first entry whose step under `rule` is not finite.
    #[cold]
    fn first_diverging(&self, rule: &StepRule, params: &[f64], grad: &[f64]) -> AlphaNetError {
        for (index, (((&theta, &g), &m), &v)) in params
            .iter()
            .zip(grad)
            .zip(&self.m)
            .zip(&self.v)
            .enumerate()
        {
            let next = rule.apply(theta, g, m, v);
            for (what, value) in [("m", next.0), ("v", next.1), ("params", next.2)] {
                if !value.is_finite() {
                    return AlphaNetError::DivergingStep { what, index, value };
                }
            }
        }
        // Not reached: the caller saw a non-finite entry, and the rule is deterministic.
        AlphaNetError::DivergingStep {
            what: "params",
            index: 0,
            value: f64::NAN,
        }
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

    /// The borrowed serialisation record.
    pub(crate) fn record(&self) -> AdamRecordRef<'_> {
        let AdamConfig {
            lr,
            beta1,
            beta2,
            eps,
        } = self.config;
        AdamRecordRef {
            lr,
            beta1,
            beta2,
            eps,
            t: self.t,
            m: &self.m,
            v: &self.v,
        }
    }
}

impl Serialize for Adam {
    fn serialize<S: Serializer>(&self, serializer: S) -> std::result::Result<S::Ok, S::Error> {
        self.record().serialize(serializer)
    }
}

/// The update of step `t` for one coordinate, the same arithmetic in the checking and
/// the committing pass (so the committed values are the checked ones, bit for bit).
struct StepRule {
    lr: f64,
    beta1: f64,
    beta2: f64,
    eps: f64,
    bc1: f64,
    bc2: f64,
}

impl StepRule {
    fn new(config: &AdamConfig, t: u64) -> Self {
        // Exact below 2^53 steps; beyond, neighbouring counts may share a bias correction,
        // which is harmless.
        let tf = t as f64;
        Self {
            lr: config.lr,
            beta1: config.beta1,
            beta2: config.beta2,
            eps: config.eps,
            bc1: 1.0 - config.beta1.powf(tf),
            bc2: 1.0 - config.beta2.powf(tf),
        }
    }

    /// `(m_t, v_t, theta_t)` from `theta_{t-1}`, `g_t`, `m_{t-1}`, `v_{t-1}`.
    #[inline]
    fn apply(&self, theta: f64, g: f64, m: f64, v: f64) -> (f64, f64, f64) {
        let m = self.beta1 * m + (1.0 - self.beta1) * g;
        let v = self.beta2 * v + (1.0 - self.beta2) * g * g;
        let m_hat = m / self.bc1;
        let v_hat = v / self.bc2;
        (m, v, theta - self.lr * m_hat / (v_hat.sqrt() + self.eps))
    }
}
