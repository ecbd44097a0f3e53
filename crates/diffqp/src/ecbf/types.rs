//! The value types of the ECBF-QP: row sets, input limits, the solution and the gradient
//! buffers of the backward.

use std::fmt;

use super::{D_MAX, M_MAX, Mode};
use crate::dense::Status;
use crate::error::{QpError, Result};

/// Rows a solution stores inline without the large buffer (every `m <= FEW` solve writes
/// only these, so a one-row solve never touches `M_MAX`-entry arrays).
pub(crate) const FEW: usize = 8;

/// A set of constraint rows `j < M_MAX` (bit `j` set iff row `j` is in the set). `Copy`
/// and four bytes, so a rollout can store one per step as the next step's warm start.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash)]
pub struct ActiveSet(u32);

impl ActiveSet {
    /// The empty set.
    pub const EMPTY: Self = Self(0);

    /// The set of the given row indices.
    ///
    /// # Errors
    /// [`QpError::WarmStartIndex`] if an index is `>= M_MAX`.
    ///
    /// # Example
    /// ```
    /// let s = diffqp::ActiveSet::from_indices(&[0, 2, 31])?;
    /// assert!(s.contains(2) && !s.contains(1));
    /// assert_eq!(s.iter().collect::<Vec<_>>(), vec![0, 2, 31]);
    /// # Ok::<(), diffqp::QpError>(())
    /// ```
    pub fn from_indices(indices: &[usize]) -> Result<Self> {
        let mut bits = 0u32;
        for &j in indices {
            if j >= M_MAX {
                return Err(QpError::WarmStartIndex { index: j, m: M_MAX });
            }
            bits |= 1 << j;
        }
        Ok(Self(bits))
    }

    /// Whether row `j` is in the set.
    #[inline]
    pub fn contains(self, j: usize) -> bool {
        j < M_MAX && self.0 & (1 << j) != 0
    }

    /// Number of rows in the set.
    #[inline]
    pub fn len(self) -> usize {
        self.0.count_ones() as usize
    }

    /// Whether the set is empty.
    #[inline]
    pub fn is_empty(self) -> bool {
        self.0 == 0
    }

    /// The rows in increasing order.
    #[inline]
    pub fn iter(self) -> impl Iterator<Item = usize> {
        let mut bits = self.0;
        std::iter::from_fn(move || {
            if bits == 0 {
                None
            } else {
                let j = bits.trailing_zeros() as usize;
                bits &= bits - 1;
                Some(j)
            }
        })
    }

    /// The bit mask.
    #[inline]
    pub fn bits(self) -> u32 {
        self.0
    }

    #[inline]
    pub(crate) const fn with(self, j: usize, on: bool) -> Self {
        if on {
            Self(self.0 | (1 << j))
        } else {
            Self(self.0 & !(1 << j))
        }
    }

    /// The rows `< m`.
    #[inline]
    pub(crate) fn restrict(self, m: usize) -> Self {
        if m >= M_MAX {
            self
        } else {
            Self(self.0 & ((1u32 << m) - 1))
        }
    }
}

/// Which input limits are active at a solution: `u_i = u_min_i` ([`ActiveBounds::lower`])
/// or `u_i = u_max_i` ([`ActiveBounds::upper`]), by the combined test of
/// [`crate::Settings::active_tol`] applied to the limit rows. At most one of the two holds
/// for a coordinate (also when `u_min_i = u_max_i`: the side whose multiplier is positive).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash)]
pub struct ActiveBounds {
    lower: u8,
    upper: u8,
}

impl ActiveBounds {
    /// No active limit.
    pub const EMPTY: Self = Self { lower: 0, upper: 0 };

    /// Whether `u_i >= u_min_i` is active.
    #[inline]
    pub fn lower(self, i: usize) -> bool {
        i < D_MAX && self.lower & (1 << i) != 0
    }

    /// Whether `u_i <= u_max_i` is active.
    #[inline]
    pub fn upper(self, i: usize) -> bool {
        i < D_MAX && self.upper & (1 << i) != 0
    }

    /// Whether coordinate `i` sits at an active limit (either side).
    #[inline]
    pub fn fixed(self, i: usize) -> bool {
        self.lower(i) || self.upper(i)
    }

    /// Number of active limits.
    #[inline]
    pub fn len(self) -> usize {
        (self.lower.count_ones() + self.upper.count_ones()) as usize
    }

    /// Whether no limit is active.
    #[inline]
    pub fn is_empty(self) -> bool {
        self.lower == 0 && self.upper == 0
    }

    /// Bit masks `(lower, upper)`: bit `i` for coordinate `i`.
    #[inline]
    pub fn bits(self) -> (u8, u8) {
        (self.lower, self.upper)
    }

    #[inline]
    pub(crate) fn with(self, i: usize, upper: bool, on: bool) -> Self {
        let set = |bits: u8| {
            if on {
                bits | (1 << i)
            } else {
                bits & !(1 << i)
            }
        };
        if upper {
            Self {
                upper: set(self.upper),
                ..self
            }
        } else {
            Self {
                lower: set(self.lower),
                ..self
            }
        }
    }
}

/// Actuator limits `u_min <= u <= u_max` of the ECBF-QP (always hard: the slack of slack
/// mode never softens them). Entries may be infinite (a one-sided or absent limit on that
/// coordinate); `u_min_i = u_max_i` fixes `u_i`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InputLimits {
    lo: [f64; D_MAX],
    hi: [f64; D_MAX],
    d: usize,
}

impl InputLimits {
    /// Limits for `u in R^d`, `d = u_min.len()`.
    ///
    /// # Errors
    /// [`QpError::InvalidParameter`] unless `1 <= d <= D_MAX`, [`QpError::Dimension`] if
    /// `u_max` has another length, [`QpError::InvalidLimits`] for a NaN, `u_min_i > u_max_i`,
    /// `u_min_i = +inf` or `u_max_i = -inf`.
    ///
    /// # Example
    /// ```
    /// use diffqp::InputLimits;
    /// // |u_0| <= 1, u_1 >= 0 with no upper limit.
    /// let lim = InputLimits::new(&[-1.0, 0.0], &[1.0, f64::INFINITY])?;
    /// assert_eq!(lim.u_max(), &[1.0, f64::INFINITY]);
    /// assert!(InputLimits::new(&[1.0], &[0.0]).is_err());
    /// # Ok::<(), diffqp::QpError>(())
    /// ```
    pub fn new(u_min: &[f64], u_max: &[f64]) -> Result<Self> {
        let d = u_min.len();
        if !(1..=D_MAX).contains(&d) {
            return Err(QpError::InvalidParameter {
                name: "d",
                value: d as f64,
                reason: "the input dimension must be in 1..=D_MAX (4)",
            });
        }
        if u_max.len() != d {
            return Err(QpError::Dimension {
                name: "u_max",
                expected: d,
                got: u_max.len(),
            });
        }
        let mut lim = Self {
            lo: [f64::NEG_INFINITY; D_MAX],
            hi: [f64::INFINITY; D_MAX],
            d,
        };
        for (i, (&lo, &hi)) in u_min.iter().zip(u_max).enumerate() {
            // `lo <= hi` is false for NaN.
            if !(lo <= hi && lo < f64::INFINITY && hi > f64::NEG_INFINITY) {
                return Err(QpError::InvalidLimits {
                    index: i,
                    u_min: lo,
                    u_max: hi,
                });
            }
            lim.lo[i] = lo;
            lim.hi[i] = hi;
        }
        Ok(lim)
    }

    /// `u_min` (`d`).
    #[inline]
    pub fn u_min(&self) -> &[f64] {
        &self.lo[..self.d]
    }

    /// `u_max` (`d`).
    #[inline]
    pub fn u_max(&self) -> &[f64] {
        &self.hi[..self.d]
    }

    /// Input dimension `d`.
    #[inline]
    pub fn d(&self) -> usize {
        self.d
    }

    /// `u_min_i`.
    #[inline]
    pub(crate) fn lo(&self, i: usize) -> f64 {
        self.lo[i]
    }

    /// `u_max_i`.
    #[inline]
    pub(crate) fn hi(&self, i: usize) -> f64 {
        self.hi[i]
    }

    /// Whether some limit is finite (otherwise the limits constrain nothing).
    #[inline]
    pub(crate) fn any_finite(&self) -> bool {
        self.lo[..self.d]
            .iter()
            .chain(&self.hi[..self.d])
            .any(|v| v.is_finite())
    }

    /// `x` clipped to `[u_min_i, u_max_i]`.
    #[inline]
    pub(crate) fn clip(&self, i: usize, x: f64) -> f64 {
        x.max(self.lo[i]).min(self.hi[i])
    }
}

/// Row multipliers: inline for `m <= FEW`, the full `M_MAX` otherwise (see [`FEW`]).
// The size difference is the point: a solve with few rows writes only the small variant.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Copy)]
pub(crate) enum Rows {
    Few([f64; FEW]),
    Many([f64; M_MAX]),
}

impl Rows {
    #[inline]
    fn lambda(&self) -> &[f64] {
        match self {
            Self::Few(lambda) => lambda,
            Self::Many(lambda) => lambda,
        }
    }
}

/// Multipliers and active flags of the input limits.
#[derive(Clone, Copy, PartialEq)]
pub(crate) struct Bounds {
    /// Multipliers of `u >= u_min` (zero where inactive or infinite).
    pub mu_lower: [f64; D_MAX],
    /// Multipliers of `u <= u_max`.
    pub mu_upper: [f64; D_MAX],
    pub active: ActiveBounds,
}

impl Bounds {
    pub(crate) const ZERO: Self = Self {
        mu_lower: [0.0; D_MAX],
        mu_upper: [0.0; D_MAX],
        active: ActiveBounds::EMPTY,
    };
}

/// Multipliers reported for a solver without limits.
static NO_MULTIPLIERS: [f64; D_MAX] = [0.0; D_MAX];

/// Solution of one ECBF-QP: small and `Copy`, it is everything [`super::EcbfQp::backward`]
/// needs besides the rows `a`, so a rollout can store one per step as its tape.
///
/// The slacks are not stored: at the optimum `delta_j = lambda_j / (2 zeta)` (the
/// stationarity of the slack), and every solve computes them in floating point as
/// `lambda_j * (0.5 / zeta)`, so [`EcbfSolution::delta`] derives them from the
/// multipliers, bit for bit as the solvers and the backward use them.
///
/// Equality (`==`) compares what the accessors return.
// Cache-line aligned and 384 bytes: returned by value, the solution is moved by `memcpy`,
// whose cost grows with the size (with a 704-byte solution, stored slacks and wide
// counters, a one-row forward + backward through `solve` took 16-20 % longer) and is
// higher for unaligned copies.
#[derive(Clone, Copy)]
#[repr(align(64))]
pub struct EcbfSolution {
    pub(crate) u: [f64; D_MAX],
    pub(crate) rows: Rows,
    /// The limits' multipliers and active flags (unspecified without limits).
    pub(crate) bounds: Bounds,
    /// `zeta` in slack mode, `0` in hard mode (see [`EcbfSolution::mode`]).
    zeta: f64,
    pub(crate) active: ActiveSet,
    pub(crate) status: Status,
    d: u8,
    m: u8,
    /// Whether solved with input limits.
    pub(crate) has_limits: bool,
}

/// `zeta` of a slack-mode solve, `0` for hard mode (valid slack weights are positive).
#[inline(always)]
fn zeta_of(mode: Mode) -> f64 {
    match mode {
        Mode::Slack(zeta) => zeta,
        Mode::Hard => 0.0,
    }
}

const _: () = assert!(D_MAX <= u8::MAX as usize);
const _: () = assert!(M_MAX <= u8::MAX as usize);
// The size is a speed contract (see the comment on the struct).
const _: () = assert!(std::mem::size_of::<EcbfSolution>() == 384);

impl EcbfSolution {
    /// A solution for `d` inputs to be filled by a solve (no rows, no limits). The row
    /// storage is the inline one whatever the row count (a solve with more rows switches
    /// it), so that its construction is a fixed sequence of stores.
    #[inline(always)]
    pub(crate) fn shell(d: usize, mode: Mode) -> Self {
        Self {
            u: [0.0; D_MAX],
            rows: Rows::Few([0.0; FEW]),
            bounds: Bounds::ZERO,
            zeta: zeta_of(mode),
            active: ActiveSet::EMPTY,
            status: Status::Optimal,
            d: d as u8,
            m: 0,
            has_limits: false,
        }
    }

    /// Set the dimensions and the mode (`d <= D_MAX`, `m <= M_MAX`).
    #[inline(always)]
    pub(crate) fn set_shape(&mut self, d: usize, m: usize, mode: Mode) {
        debug_assert!(d <= D_MAX && m <= M_MAX);
        self.d = d as u8;
        self.m = m as u8;
        self.zeta = zeta_of(mode);
    }

    /// Record whether the solve has limits, and if so zero their multipliers (without
    /// limits they are never read: fewer stores to reload when the solution is moved).
    #[inline(always)]
    pub(crate) fn reset_bounds(&mut self, has_limits: bool) {
        if has_limits {
            self.bounds = Bounds::ZERO;
        }
        self.has_limits = has_limits;
    }

    /// `lambda` with room for at least `m` rows; entries `>= m` are unspecified.
    #[inline]
    pub(crate) fn rows_mut(&mut self, m: usize) -> &mut [f64] {
        if m > FEW && matches!(self.rows, Rows::Few(_)) {
            self.rows = Rows::Many([0.0; M_MAX]);
        }
        match &mut self.rows {
            Rows::Few(lambda) => lambda,
            Rows::Many(lambda) => lambda,
        }
    }

    /// `1 / (2 zeta)` of the solve (`0` in hard mode), as the solvers compute it.
    #[inline]
    fn inv2z(&self) -> f64 {
        if self.zeta > 0.0 {
            0.5 / self.zeta
        } else {
            0.0
        }
    }

    /// The filtered input `u*` (`d`).
    #[inline]
    pub fn u(&self) -> &[f64] {
        &self.u[..self.d()]
    }
    /// The slacks `delta*_j = lambda_j / (2 zeta) >= 0` (`m` values, computed as
    /// `lambda_j * (0.5 / zeta)`; zeros in hard mode).
    ///
    /// ```
    /// use diffqp::{EcbfQp, Mode};
    /// let qp = EcbfQp::new(2, 1)?;
    /// // a . u + b + delta >= 0 with a = (1, 0), b = -1: u_0 and delta share the deficit.
    /// let sol = qp.solve(&[0.0, 0.0], &[1.0, 0.0], &[-1.0], Mode::Slack(1.0), None)?;
    /// let delta: Vec<f64> = sol.delta().collect();
    /// assert_eq!(delta, [sol.lambda()[0] / 2.0]);
    /// assert!((sol.u()[0] + delta[0] - 1.0).abs() < 1e-15);
    /// # Ok::<(), diffqp::QpError>(())
    /// ```
    #[inline]
    pub fn delta(&self) -> Slacks<'_> {
        Slacks {
            lambda: self.lambda().iter(),
            inv2z: self.inv2z(),
        }
    }
    /// Multipliers `lambda >= 0` of the rows (`m`).
    #[inline]
    pub fn lambda(&self) -> &[f64] {
        &self.rows.lambda()[..self.m()]
    }
    /// Active rows (combined test, see [`crate::dense`]); the warm start of the next step.
    #[inline]
    pub fn active(&self) -> ActiveSet {
        self.active
    }
    /// [`Status::Optimal`] or [`Status::Degenerate`] (some row or limit weakly active).
    #[inline]
    pub fn status(&self) -> Status {
        self.status
    }
    /// The mode it was solved in.
    #[inline]
    pub fn mode(&self) -> Mode {
        if self.zeta > 0.0 {
            Mode::Slack(self.zeta)
        } else {
            Mode::Hard
        }
    }
    /// Input dimension `d`.
    #[inline]
    pub fn d(&self) -> usize {
        usize::from(self.d)
    }
    /// Number of rows `m`.
    #[inline]
    pub fn m(&self) -> usize {
        usize::from(self.m)
    }
    /// Whether the problem had input limits.
    #[inline]
    pub fn has_limits(&self) -> bool {
        self.has_limits
    }
    /// The active input limits (empty without limits).
    #[inline]
    pub fn active_bounds(&self) -> ActiveBounds {
        if self.has_limits {
            self.bounds.active
        } else {
            ActiveBounds::EMPTY
        }
    }
    /// Multipliers `mu_lower >= 0` of `u >= u_min` (`d`; zeros where the limit is inactive
    /// or infinite, and without limits).
    #[inline]
    pub fn mu_lower(&self) -> &[f64] {
        let b = if self.has_limits {
            &self.bounds.mu_lower
        } else {
            &NO_MULTIPLIERS
        };
        &b[..self.d()]
    }
    /// Multipliers `mu_upper >= 0` of `u <= u_max` (`d`).
    #[inline]
    pub fn mu_upper(&self) -> &[f64] {
        let b = if self.has_limits {
            &self.bounds.mu_upper
        } else {
            &NO_MULTIPLIERS
        };
        &b[..self.d()]
    }
    /// Objective `|u - u_perf|^2 + zeta |delta|^2` (without the slack term in hard mode).
    pub fn objective(&self, u_perf: &[f64]) -> f64 {
        let du: f64 = self
            .u()
            .iter()
            .zip(u_perf)
            .map(|(u, p)| (u - p) * (u - p))
            .sum();
        match self.mode() {
            Mode::Slack(zeta) => du + zeta * self.delta().map(|v| v * v).sum::<f64>(),
            Mode::Hard => du,
        }
    }
}

impl PartialEq for EcbfSolution {
    fn eq(&self, other: &Self) -> bool {
        self.d == other.d
            && self.m == other.m
            && self.mode() == other.mode()
            && self.u() == other.u()
            && self.lambda() == other.lambda()
            && self.active == other.active
            && self.status == other.status
            && self.has_limits() == other.has_limits()
            && self.active_bounds() == other.active_bounds()
            && self.mu_lower() == other.mu_lower()
            && self.mu_upper() == other.mu_upper()
    }
}

impl fmt::Debug for EcbfSolution {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut s = f.debug_struct("EcbfSolution");
        s.field("mode", &self.mode())
            .field("u", &self.u())
            .field("lambda", &self.lambda())
            .field("delta", &self.delta().collect::<Vec<_>>())
            .field("active", &self.active.iter().collect::<Vec<_>>())
            .field("status", &self.status);
        if self.has_limits() {
            s.field("active_bounds", &self.active_bounds())
                .field("mu_lower", &self.mu_lower())
                .field("mu_upper", &self.mu_upper());
        }
        s.finish()
    }
}

/// The slacks of an [`EcbfSolution`], `delta_j = lambda_j / (2 zeta)` (computed as
/// `lambda_j * (0.5 / zeta)`) in row order, zeros in hard mode; see [`EcbfSolution::delta`].
#[derive(Debug, Clone)]
pub struct Slacks<'s> {
    lambda: std::slice::Iter<'s, f64>,
    inv2z: f64,
}

impl Iterator for Slacks<'_> {
    type Item = f64;

    #[inline]
    fn next(&mut self) -> Option<f64> {
        self.lambda.next().map(|l| l * self.inv2z)
    }

    #[inline]
    fn size_hint(&self) -> (usize, Option<usize>) {
        self.lambda.size_hint()
    }
}

impl ExactSizeIterator for Slacks<'_> {}

impl std::iter::FusedIterator for Slacks<'_> {}

/// Output buffers of [`super::EcbfQp::backward_full`]: the gradients of the loss with
/// respect to every input of the ECBF-QP, overwritten by the call.
#[derive(Debug)]
pub struct EcbfGrads<'g> {
    /// `dl/du_perf` (`d`).
    pub u_perf: &'g mut [f64],
    /// `dl/da` (`m x d`, row-major).
    pub a: &'g mut [f64],
    /// `dl/db` (`m`).
    pub b: &'g mut [f64],
    /// `dl/du_min` (`d`; zero for inactive or infinite limits and without limits).
    pub u_min: &'g mut [f64],
    /// `dl/du_max` (`d`).
    pub u_max: &'g mut [f64],
}
