//! The bounded head of the alpha-net: network outputs `o` to valid poles `p` (the paper's
//! `p_i = ReLU(o_i - b_i) + b_i`).
//!
//! ```text
//! p_i = max(o_i, b_i(x_0, p_1..p_{i-1})) = ReLU(o_i - b_i) + b_i,   i = 1..r,
//! ```
//!
//! applied **sequentially**: `b_i` is computed from the final `p_1..p_{i-1}`. With the
//! family `v_0 = h`, `v_i = v_{i-1}' + p_i v_{i-1}` (the ECBF condition
//! `L_f^r h + L_g L_f^(r-1) h u >= -K_alpha eta` is `v_r >= 0`, with `K_alpha` the
//! coefficients of `prod_i (s + p_i)`), the bounds are
//!
//! ```text
//! b_i = max(-v_{i-1}'(x_0) / v_{i-1}(x_0), 0) + eps   (i < r),      b_r = eps,
//! ```
//!
//! evaluated by [`ecbf::validity_bound`] from `eta0 = [h, h', ..., h^(r-1)]` at `x_0`.
//! Every `p` it returns therefore has `p_i >= b_i > 0` and
//! `v_i(x_0) >= eps v_{i-1}(x_0) > 0` for `i < r`: `x_0` lies in every set
//! `{v_i >= 0}`, so enforcing `v_r >= 0` keeps `h(x(t)) >= 0` (Nguyen & Sreenath 2016).
//! The margin `eps` (rather than the paper's `max(., eps)`) keeps `v_i(x_0) > 0`, so the
//! next bound never divides by zero.
//!
//! Backward (reverse over `i = r..1`, `p̄` accumulated as it goes):
//!
//! ```text
//! o_i > b_i  (network branch):  ō_i += p̄_i
//! o_i <= b_i (bound branch):    (η̄_0, p̄_1..p̄_{i-1}) += p̄_i * ∂b_i/∂(η_0, p_1..p_{i-1})
//! ```
//!
//! so `dp_i/dp_j` for `j < i` flows through `b_i` whenever the bound is the branch taken.
//! Convention at the tie `o_i == b_i`: the bound branch, i.e. `ReLU'(0) = 0` in
//! `ReLU(o_i - b_i) + b_i` (PyTorch's convention, the derivative from the side `o_i < b_i`).
//!
//! The same head clamps any candidate poles to the validity bounds: passing scaled poles
//! `c p` as `o` returns `max(c p_i, b_i)`, with [`HeadTape::bound_active`] telling which
//! entries were clamped (the paper's ablation with scaled poles).
//!
//! **Optional upper cap** ([`HeadTape::set_cap`]): `p_i = min(max(o_i, b_i), p_max)`. Used
//! for systems without a sampled-data guarantee, where large poles `p dt` make the
//! zero-order-hold filter unsafe between samples. A capped entry passes no gradient
//! (the `min` branch is constant); a bound above the cap is an error
//! ([`AlphaNetError::BoundAboveCap`]): the start needs poles the cap forbids.

use crate::error::{AlphaNetError, Result, check_finite, check_len, check_limit};
use crate::limits::MAX_ORDER;

/// What [`head_backward`] needs from one [`head_forward`], plus its scratch buffers. Build
/// once per system order with [`HeadTape::new`] and reuse (no allocation per call).
#[derive(Clone, Debug)]
pub struct HeadTape {
    eps: f64,
    eta0: Vec<f64>,
    p: Vec<f64>,
    b: Vec<f64>,
    bound_active: Vec<bool>,
    capped: Vec<bool>,
    cap: f64,
    /// `p̄`, accumulated during the reverse sweep.
    p_bar: Vec<f64>,
    /// `η̄_0` of the bound VJPs, before it is added to the caller's slice.
    eta0_bar: Vec<f64>,
    filled: bool,
}

impl HeadTape {
    /// A tape for system order `r` (number of poles).
    ///
    /// # Errors
    /// [`AlphaNetError::ZeroDimension`] if `r == 0`, [`AlphaNetError::TooLarge`] if
    /// `r > MAX_ORDER` (the bounds are defined up to that order).
    ///
    /// # Example
    /// ```
    /// use alphanet::{HeadTape, head_forward};
    /// let mut tape = HeadTape::new(2)?;
    /// let mut p = [0.0; 2];
    /// // h(x0) = 1, h'(x0) = -2: b_1 = max(2 / 1, 0) + 0.1 = 2.1; b_2 = eps = 0.1.
    /// head_forward(&[1.0, 3.0], &[1.0, -2.0], 0.1, &mut p, &mut tape)?;
    /// assert!((p[0] - 2.1).abs() < 1e-12 && p[1] == 3.0);
    /// assert_eq!(tape.bound_active(), &[true, false]);
    /// # Ok::<(), alphanet::AlphaNetError>(())
    /// ```
    pub fn new(r: usize) -> Result<Self> {
        if r == 0 {
            return Err(AlphaNetError::ZeroDimension {
                what: "system order r".into(),
            });
        }
        check_limit(|| "system order r".into(), r, MAX_ORDER)?;
        Ok(Self::alloc(r))
    }

    /// A tape for order `1 <= r <= MAX_ORDER` (the caller guarantees it).
    pub(crate) fn alloc(r: usize) -> Self {
        Self {
            eps: 0.0,
            eta0: vec![0.0; r],
            p: vec![0.0; r],
            b: vec![0.0; r],
            bound_active: vec![false; r],
            capped: vec![false; r],
            cap: f64::INFINITY,
            p_bar: vec![0.0; r],
            eta0_bar: vec![0.0; r],
            filled: false,
        }
    }

    /// System order `r` this tape is for.
    #[must_use]
    pub fn order(&self) -> usize {
        self.p.len()
    }

    /// Bounds `b_1..b_r` of the last forward.
    #[must_use]
    pub fn bounds(&self) -> &[f64] {
        &self.b
    }

    /// Poles `p_1..p_r` of the last forward.
    #[must_use]
    pub fn poles(&self) -> &[f64] {
        &self.p
    }

    /// For each `i`, whether the bound branch was taken (`o_i <= b_i`, so `p_i = b_i`).
    #[must_use]
    pub fn bound_active(&self) -> &[bool] {
        &self.bound_active
    }

    /// For each `i`, whether the cap was the branch taken (`p_i = p_max`).
    #[must_use]
    pub fn capped(&self) -> &[bool] {
        &self.capped
    }

    /// The upper cap `p_max` (`+inf`: none).
    #[must_use]
    pub fn cap(&self) -> f64 {
        self.cap
    }

    /// Sets the upper cap `p_max` of the poles (`+inf` for none; module docs).
    ///
    /// # Errors
    /// [`AlphaNetError::InvalidCap`] unless `p_max > 0` (NaN refused).
    ///
    /// # Example
    /// ```
    /// use alphanet::{HeadTape, head_forward};
    /// let mut tape = HeadTape::new(2)?;
    /// tape.set_cap(25.0)?;
    /// let mut p = [0.0; 2];
    /// head_forward(&[40.0, 3.0], &[1.0, 0.0], 0.1, &mut p, &mut tape)?;
    /// assert_eq!(p, [25.0, 3.0]);
    /// assert_eq!(tape.capped(), &[true, false]);
    /// # Ok::<(), alphanet::AlphaNetError>(())
    /// ```
    pub fn set_cap(&mut self, p_max: f64) -> Result<()> {
        if p_max.is_nan() || p_max <= 0.0 {
            return Err(AlphaNetError::InvalidCap(p_max));
        }
        self.cap = p_max;
        Ok(())
    }

    /// Whether the tape holds a forward pass.
    #[must_use]
    pub fn has_forward(&self) -> bool {
        self.filled
    }
}

/// Forward of the head: writes `p_i = max(o_i, b_i(eta0, p_1..p_{i-1}))` to `p_out` and
/// records the branches in `tape`. Allocation-free. On error the tape holds no forward.
///
/// `o`, `eta0` (`[h, h', ..., h^(r-1)]` at `x_0`) and `p_out` all have length `r`; `eps`
/// is the margin of the bounds (module docs), finite and positive.
///
/// # Errors
/// [`AlphaNetError::LengthMismatch`], [`AlphaNetError::NonFinite`] (`o`, `eta0`),
/// [`AlphaNetError::InvalidEps`], and [`AlphaNetError::Bound`] when a bound cannot be
/// evaluated (for example `h(x_0) <= 0`: a start inside or on the obstacle), or
/// [`AlphaNetError::BoundUnresolved`] when the bounds grow beyond what f64 resolves.
pub fn head_forward(
    o: &[f64],
    eta0: &[f64],
    eps: f64,
    p_out: &mut [f64],
    tape: &mut HeadTape,
) -> Result<()> {
    tape.filled = false;
    let r = tape.order();
    check_len("o", r, o.len())?;
    check_len("eta0", r, eta0.len())?;
    check_len("p_out", r, p_out.len())?;
    check_finite("o", o)?;
    check_finite("eta0", eta0)?;
    if !(eps.is_finite() && eps > 0.0) {
        return Err(AlphaNetError::InvalidEps(eps));
    }
    tape.eps = eps;
    tape.eta0.copy_from_slice(eta0);
    for i in 1..=r {
        let b = ecbf::validity_bound(i, eta0, &tape.p[..i - 1], eps).map_err(|source| {
            match source {
                // The previous pole is its own bound: v_{i-1} = eps v_{i-2} > 0 up to
                // rounding, so a non-positive value is rounding, not a pole too small.
                ecbf::Error::NonPositiveV { value, .. } if i > 1 && tape.bound_active[i - 2] => {
                    AlphaNetError::BoundUnresolved {
                        i,
                        prev: i - 1,
                        pole: tape.p[i - 2],
                        value,
                    }
                }
                source => AlphaNetError::Bound { i, source },
            }
        })?;
        let k = i - 1;
        if b > tape.cap {
            return Err(AlphaNetError::BoundAboveCap {
                i,
                bound: b,
                cap: tape.cap,
            });
        }
        // Tie -> bound branch: ReLU'(0) = 0 in ReLU(o - b) + b.
        let bound = o[k] <= b;
        tape.b[k] = b;
        tape.bound_active[k] = bound;
        let p = if bound { b } else { o[k] };
        tape.capped[k] = p > tape.cap;
        tape.p[k] = p.min(tape.cap);
    }
    p_out.copy_from_slice(&tape.p);
    tape.filled = true;
    Ok(())
}

/// Backward of the last [`head_forward`] in `tape`: given `p_bar = dL/dp`, **adds**
/// `dL/do` to `o_bar` and, if given, `dL/deta0` (through the bounds) to `eta0_bar`.
/// Allocation-free; the tape keeps its forward, so the backward may be repeated.
///
/// # Errors
/// [`AlphaNetError::BackwardBeforeForward`], [`AlphaNetError::LengthMismatch`],
/// [`AlphaNetError::NonFinite`] (`p_bar`), [`AlphaNetError::Bound`] if a bound's VJP
/// fails. Nothing is written to `o_bar` / `eta0_bar` on error.
pub fn head_backward(
    tape: &mut HeadTape,
    p_bar: &[f64],
    o_bar: &mut [f64],
    eta0_bar: Option<&mut [f64]>,
) -> Result<()> {
    if !tape.filled {
        return Err(AlphaNetError::BackwardBeforeForward("head tape"));
    }
    let r = tape.order();
    check_len("p_bar", r, p_bar.len())?;
    check_finite("p_bar", p_bar)?;
    check_len("o_bar", r, o_bar.len())?;
    if let Some(e) = &eta0_bar {
        check_len("eta0_bar", r, e.len())?;
    }
    tape.p_bar.copy_from_slice(p_bar);
    tape.eta0_bar.fill(0.0);
    for i in (1..=r).rev() {
        let k = i - 1;
        let g = tape.p_bar[k];
        if tape.bound_active[k] && !tape.capped[k] && g != 0.0 {
            ecbf::validity_bound_vjp(
                i,
                &tape.eta0,
                &tape.p[..k],
                tape.eps,
                g,
                &mut tape.eta0_bar,
                &mut tape.p_bar[..k],
            )
            .map_err(|source| AlphaNetError::Bound { i, source })?;
        }
    }
    for (k, (ob, pb)) in o_bar.iter_mut().zip(&tape.p_bar).enumerate() {
        if !tape.bound_active[k] && !tape.capped[k] {
            *ob += pb;
        }
    }
    if let Some(e) = eta0_bar {
        for (x, &d) in e.iter_mut().zip(&tape.eta0_bar) {
            *x += d;
        }
    }
    Ok(())
}
