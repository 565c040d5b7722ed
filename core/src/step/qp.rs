//! The least-distance QP of the safety layer (`docs/step.md`, section 8):
//!
//! ```text
//! minimise  1/2 |x - x0|^2 + 1/2 sum_i r_i s_i^2   subject to   c_i . x + r_i s_i >= d_i
//! ```
//!
//! with one row `c_i` per constraint and a regularisation `r_i >= 0` (0: a hard constraint;
//! `r_i > 0`: a soft one whose violation costs `1 / r_i` per squared unit). Solved exactly by
//! the dual active-set method of Goldfarb and Idnani (1983) for an identity Hessian: start at
//! the unconstrained minimum `x0`, add the most violated constraint, step along the direction
//! that keeps the active ones tight, and drop an active constraint whose multiplier would turn
//! negative. Every iterate is dual feasible, so the first primal-feasible one is optimal, and a
//! violated constraint that no step can reach proves the hard problem infeasible.
//!
//! The layer's task-weighted metric becomes this identity one by a change of variables
//! (`safety.rs`).
//!
//! For the few variables of an arm (n joints, at most n hard constraints tight at once) the
//! hard active rows are orthogonalised in their order in the active set, and the factor of a
//! leading run of them is kept from one iteration to the next (a constraint is added at the
//! end, a dropped one replaced by the last): the same arithmetic as a fresh factorisation,
//! done once per row; an entering row's orthogonalisation for its step is its column of the
//! factor. Soft rows (only after the hard problem proved infeasible) solve their Gram system
//! by Cholesky, whose factor of a leading run is kept in the same way.
//!
//! A row may be deferred ([`LeastDistanceQp::push_deferred`]): given by its bound alone, with
//! [`DeferredRows`] to build it and to bound its shortfall cheaply. The search for the most
//! violated constraint skips a deferred row whose bound shows it cannot beat the worst one
//! found so far, and builds it only when it cannot be ruled out: the answer is the same to
//! the last bit (a skipped row would not have been chosen), and of many constraints that
//! hold with a margin, as the dampers of far pairs do, none is built or evaluated exactly.

use super::pinv::{extend_copy, resize_zeros};

/// How a solve ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum QpOutcome {
    /// The optimum: every constraint holds (soft ones through their slack).
    Solved,
    /// The hard constraints admit no `x`: a violated one lies in the span of the active
    /// ones with no multiplier left to release (or the iteration cap was reached).
    Infeasible,
}

/// A constraint whose component orthogonal to the active ones has less than this fraction of
/// its squared norm counts as dependent on them (a step along it would be ill-conditioned).
const DEPENDENCE_TOLERANCE: f64 = 1e-12;

/// A violation at or below this (in the constraint's own unit) counts as satisfied.
pub const FEASIBILITY_TOLERANCE: f64 = 1e-12;

/// Relative allowance for rounding in the tests that skip a deferred row: far above what two
/// evaluations of a shortfall of an arm's size can differ by, far below the margins that make
/// the skip worth having.
pub(crate) const SKIP_ROUNDING: f64 = 1e-9;

/// The skip test of a row: `base + size R <= worst` rules it out (`base = lower +
/// SKIP_ROUNDING |lower|` for a deferred row, infinite for a given one).
#[derive(Debug, Clone, Copy)]
struct Screen {
    base: f64,
    size: f64,
    /// A deferred row not built yet.
    pending: bool,
    /// In the active set (`active.contains`, without the search through it).
    active: bool,
}

/// The rows of [`LeastDistanceQp::push_deferred`]: built on demand, and with a cheap bound on
/// their shortfall for the search for the most violated constraint.
pub(crate) trait DeferredRows {
    /// Called before each search while a deferred row is not built yet, at the search's
    /// point `x`: a reach `R` such that every deferred row's shortfall `lower_i - row_i . x`,
    /// as [`LeastDistanceQp`] computes it, is at most `lower_i + SKIP_ROUNDING |lower_i| +
    /// size_i R` (`size_i` given with the row).
    fn moved_to(&mut self, x: &[f64]) -> f64;

    /// A closer upper bound on row `i`'s shortfall at the point of the last
    /// [`moved_to`](Self::moved_to), rounding included, for a row the reach did not rule
    /// out and that is not built yet.
    fn shortfall_bound(&self, i: usize, lower: f64) -> f64;

    /// Writes row `i` into `out`, every entry (`out` holds what was there before).
    fn build(&mut self, i: usize, out: &mut [f64]);
}

/// No deferred rows ([`LeastDistanceQp::solve`]).
struct NoDeferredRows;

impl DeferredRows for NoDeferredRows {
    fn moved_to(&mut self, _: &[f64]) -> f64 {
        f64::INFINITY
    }

    fn shortfall_bound(&self, _: usize, _: f64) -> f64 {
        f64::INFINITY
    }

    fn build(&mut self, _: usize, _: &mut [f64]) {
        panic!("a deferred row needs LeastDistanceQp::solve_with_rows");
    }
}

/// The constraint rows, their bounds and the solver's scratch, reused across steps. Public
/// for benchmarks and for callers with a least-distance problem of their own.
///
/// # Example
/// ```
/// use linkavoid::step::{LeastDistanceQp, QpOutcome};
/// let mut qp = LeastDistanceQp::default();
/// qp.reset(2);
/// qp.push(&[1.0, 1.0], 2.0); // x + y >= 2
/// let mut x = Vec::new();
/// assert_eq!(qp.solve(&[0.0, 0.0], &mut x), QpOutcome::Solved);
/// assert!((x[0] - 1.0).abs() < 1e-15 && (x[1] - 1.0).abs() < 1e-15);
/// ```
#[derive(Debug, Clone, Default)]
pub struct LeastDistanceQp {
    n: usize,
    /// Row `i` is `rows[i n .. (i + 1) n]`. Never shrunk, so the rows of a step are written
    /// over those of the last one, not zeroed first.
    rows: Vec<f64>,
    lower: Vec<f64>,
    regularisation: Vec<f64>,
    screen: Vec<Screen>,
    /// Deferred rows not built yet.
    pending_rows: usize,
    multipliers: Vec<f64>,
    active: Vec<usize>,
    /// The Cholesky factor of `H_AA` for a leading run of the active rows (packed lower
    /// triangle), kept across iterations of a solve as the QR factor is.
    gram: Vec<f64>,
    /// The constraints of `gram`, in order.
    gram_rows: Vec<usize>,
    coupling: Vec<f64>,
    direction: Vec<f64>,
    qr: ActiveQr,
}

/// `C_A^T = Q R` for a leading run of the active rows, kept across iterations of a solve.
#[derive(Debug, Clone, Default)]
struct ActiveQr {
    /// The constraints factored, in order.
    rows: Vec<usize>,
    /// `Q`: one orthonormal row of n per constraint.
    q: Vec<f64>,
    /// `R`, upper triangular, packed by columns: `(b, a)` for `b <= a` at `a (a + 1) / 2 + b`.
    r: Vec<f64>,
    /// `Q^T c_p` of the last direction (before the solve with `R`): the new column of `R`
    /// when `p` joins the active set.
    projection: Vec<f64>,
}

impl LeastDistanceQp {
    /// Clears the rows for a problem in `n` variables.
    pub fn reset(&mut self, n: usize) {
        self.n = n;
        self.lower.clear();
        self.regularisation.clear();
        self.screen.clear();
        self.pending_rows = 0;
    }

    /// Adds the hard constraint `row . x >= lower`.
    ///
    /// # Panics
    /// If `row` does not have one entry per variable.
    pub fn push(&mut self, row: &[f64], lower: f64) {
        assert_eq!(row.len(), self.n, "a row has one entry per variable");
        self.row_room(self.len()).copy_from_slice(row);
        self.push_given(lower);
    }

    /// Adds the hard bound `sign x_j >= lower` (`sign` is 1 or -1).
    pub fn push_bound(&mut self, j: usize, sign: f64, lower: f64) {
        let row = self.row_room(self.len());
        row.fill(0.0);
        row[j] = sign;
        self.push_given(lower);
    }

    /// The storage of row `i`, grown if need be (its entries left as they were).
    fn row_room(&mut self, i: usize) -> &mut [f64] {
        let end = (i + 1) * self.n;
        if self.rows.len() < end {
            self.rows.resize(end, 0.0);
        }
        &mut self.rows[i * self.n..end]
    }

    fn push_given(&mut self, lower: f64) {
        self.lower.push(lower);
        self.regularisation.push(0.0);
        self.screen.push(Screen {
            base: f64::INFINITY,
            size: 0.0,
            pending: false,
            active: false,
        });
    }

    /// Adds the hard constraint `row . x >= lower` whose row the [`DeferredRows`] of
    /// [`solve_with_rows`](Self::solve_with_rows) builds when it is first needed (its index
    /// is this constraint's, [`len`](Self::len) before the call), with the `size` of
    /// [`DeferredRows::moved_to`].
    pub(crate) fn push_deferred(&mut self, lower: f64, size: f64) {
        // Its room in `rows` is made by the solve, for all rows at once.
        self.lower.push(lower);
        self.regularisation.push(0.0);
        self.screen.push(Screen {
            base: lower + SKIP_ROUNDING * lower.abs(),
            size,
            pending: true,
            active: false,
        });
        self.pending_rows += 1;
    }

    /// Number of constraints.
    #[allow(clippy::len_without_is_empty)]
    pub fn len(&self) -> usize {
        self.lower.len()
    }

    /// Row `i` (unspecified for a deferred row not built yet).
    pub fn row(&self, i: usize) -> &[f64] {
        &self.rows[i * self.n..(i + 1) * self.n]
    }

    /// Makes row `i` soft with regularisation `r > 0`.
    pub fn soften(&mut self, i: usize, r: f64) {
        self.regularisation[i] = r;
    }

    /// `lower_i - row_i . x`: how far `x` falls short of row `i` (negative when it holds).
    pub fn shortfall(&self, i: usize, x: &[f64]) -> f64 {
        self.lower[i] - dot(self.row(i), x)
    }

    /// Solves from `x0` into `x`.
    // Rows can be deferred only inside the crate (`push_deferred`), whose callers solve with
    // `solve_with_rows`: here every row is given, so `NoDeferredRows::build` is never called.
    pub fn solve(&mut self, x0: &[f64], x: &mut Vec<f64>) -> QpOutcome {
        self.solve_with_rows(x0, x, &mut NoDeferredRows)
    }

    /// Solves from `x0` into `x`, with `rows` building and bounding the deferred rows (built
    /// rows are kept for later solves until [`reset`](Self::reset)).
    pub(crate) fn solve_with_rows(
        &mut self,
        x0: &[f64],
        x: &mut Vec<f64>,
        rows: &mut impl DeferredRows,
    ) -> QpOutcome {
        self.active.clear();
        self.solve_from_active(x0, x, rows)
    }

    /// [`solve_with_rows`](Self::solve_with_rows) again after rows were softened, started
    /// from the active set the last solve ended with where that is dual feasible for the
    /// softened problem: the active set of an infeasible hard solve, whose soft solve would
    /// mostly retrace its steps. The optimum is the same (the problem is strictly convex);
    /// the path to it, hence its last bits, may differ.
    pub(crate) fn resolve_with_rows(
        &mut self,
        x0: &[f64],
        x: &mut Vec<f64>,
        rows: &mut impl DeferredRows,
    ) -> QpOutcome {
        if !self.active_is_dual_feasible(x0, x) {
            self.active.clear();
        }
        self.solve_from_active(x0, x, rows)
    }

    /// The minimum with the active rows tight, `x = x0 + C_A^T u` for `H_AA u = d_A - C_A x0`
    /// (`H = C C^T + diag(r)`), into `x` and the multipliers; true if every `u_i >= 0`, the
    /// condition for the dual method to start there.
    fn active_is_dual_feasible(&mut self, x0: &[f64], x: &mut Vec<f64>) -> bool {
        with_count!(self.n, |count| self
            .active_is_dual_feasible_for(x0, x, count))
    }

    /// [`active_is_dual_feasible`](Self::active_is_dual_feasible) for `self.n ==
    /// count.get()` (the same arithmetic, the products over a row unrolled).
    #[inline(always)]
    fn active_is_dual_feasible_for(
        &mut self,
        x0: &[f64],
        x: &mut Vec<f64>,
        count: impl Count,
    ) -> bool {
        let n = count.get();
        self.gram_rows.clear();
        if self.active.is_empty() || !self.factor_gram(count) {
            return false;
        }
        self.coupling.clear();
        for &i in &self.active {
            self.coupling
                .push(self.lower[i] - dot(&self.rows[i * n..(i + 1) * n], &x0[..n]));
        }
        solve_packed(&self.gram, self.active.len(), &mut self.coupling);
        if !self.coupling.iter().all(|&u| u >= 0.0) {
            return false;
        }
        x.clear();
        extend_copy(x, x0);
        for (&i, &u) in self.active.iter().zip(&self.coupling) {
            self.multipliers[i] = u;
            for (x, &c) in x[..n].iter_mut().zip(&self.rows[i * n..(i + 1) * n]) {
                *x += u * c;
            }
        }
        true
    }

    /// The dual active-set iteration from the active set in `active` (empty: from `x0`;
    /// else `x` and the multipliers of the active rows hold its point).
    fn solve_from_active(
        &mut self,
        x0: &[f64],
        x: &mut Vec<f64>,
        rows: &mut impl DeferredRows,
    ) -> QpOutcome {
        with_count!(self.n, |count| self
            .solve_from_active_for(x0, x, rows, count))
    }

    /// [`solve_from_active`](Self::solve_from_active) for `self.n == count.get()`: with n a
    /// constant the products over a row unroll, without the loops' branches (the same
    /// arithmetic).
    #[inline(always)]
    fn solve_from_active_for(
        &mut self,
        x0: &[f64],
        x: &mut Vec<f64>,
        rows: &mut impl DeferredRows,
        count: impl Count,
    ) -> QpOutcome {
        let (n, m) = (count.get(), self.len());
        if self.rows.len() < m * n {
            self.rows.resize(m * n, 0.0);
        }
        // A constraint's multiplier is zeroed when it is chosen to enter (the others are not
        // read), so the vector is only grown.
        if self.multipliers.len() < m {
            self.multipliers.resize(m, 0.0);
        }
        // The factors of a warm start's active set are kept (rows and regularisations are
        // as they were when they were made).
        if self.active.is_empty() {
            x.clear();
            extend_copy(x, x0);
            self.qr.rows.clear();
            self.gram_rows.clear();
        }
        self.screen
            .iter_mut()
            .for_each(|screen| screen.active = false);
        for &i in &self.active {
            self.screen[i].active = true;
        }
        // Each outer iteration adds one constraint for good; each inner one drops one. Neither
        // can repeat a working set, so these caps are never reached by exact arithmetic.
        let max_steps = 4 * (m + n) + 16;
        let mut steps = 0;
        loop {
            let mut entering = None;
            let mut worst = FEASIBILITY_TOLERANCE;
            // Once every deferred row is built the reach would only spare a few products,
            // for more work than they cost: every row is then evaluated (the same choice: a
            // row the reach rules out is never the most violated).
            let reach = if self.pending_rows > 0 {
                rows.moved_to(x)
            } else {
                f64::INFINITY
            };
            for (i, screen) in self.screen.iter_mut().enumerate() {
                if screen.active || screen.base + screen.size * reach <= worst {
                    continue;
                }
                if screen.pending {
                    if rows.shortfall_bound(i, self.lower[i]) <= worst {
                        continue;
                    }
                    rows.build(i, &mut self.rows[i * n..(i + 1) * n]);
                    screen.pending = false;
                    self.pending_rows -= 1;
                }
                // `shortfall(i, x)`, by fields (the screen is borrowed).
                let shortfall = self.lower[i] - dot(&self.rows[i * n..(i + 1) * n], &x[..n]);
                if shortfall > worst {
                    worst = shortfall;
                    entering = Some(i);
                }
            }
            let Some(p) = entering else {
                return QpOutcome::Solved;
            };
            self.multipliers[p] = 0.0;
            // The search's shortfall of `p` is the step's first one: the same point, no
            // multiplier yet (`r_p u_p` is 0), the same sum.
            let mut searched_shortfall = Some(worst);
            loop {
                steps += 1;
                if steps > max_steps {
                    return QpOutcome::Infeasible;
                }
                let soft = self
                    .active
                    .iter()
                    .chain([&p])
                    .any(|&i| self.regularisation[i] > 0.0);
                let conditioned = if soft {
                    self.direction_from_gram(p)
                } else {
                    self.direction_from_qr(p)
                };
                if !conditioned {
                    return QpOutcome::Infeasible;
                }
                // Every product over slices of the constant length n (unrolled).
                let (row_p, direction) = (&self.rows[p * n..(p + 1) * n], &self.direction[..n]);
                let norm2 = dot(row_p, row_p) + self.regularisation[p];
                let curvature = if soft {
                    dot(row_p, direction) + self.regularisation[p]
                } else {
                    dot(direction, direction)
                };
                let shortfall = searched_shortfall.take().unwrap_or_else(|| {
                    self.lower[p]
                        - dot(row_p, &x[..n])
                        - self.regularisation[p] * self.multipliers[p]
                });
                let full_step = if curvature > DEPENDENCE_TOLERANCE * norm2 {
                    shortfall / curvature
                } else {
                    f64::INFINITY
                };
                let mut partial_step = f64::INFINITY;
                let mut blocking = None;
                for (a, (&i, &u)) in self.active.iter().zip(&self.coupling).enumerate() {
                    if u < 0.0 {
                        let t = self.multipliers[i] / -u;
                        if t < partial_step {
                            partial_step = t;
                            blocking = Some(a);
                        }
                    }
                }
                let t = full_step.min(partial_step);
                if !t.is_finite() {
                    return QpOutcome::Infeasible;
                }
                for (xi, &z) in x[..n].iter_mut().zip(&self.direction[..n]) {
                    *xi += t * z;
                }
                for (&i, &u) in self.active.iter().zip(&self.coupling) {
                    self.multipliers[i] += t * u;
                }
                self.multipliers[p] += t;
                match blocking {
                    Some(a) if partial_step < full_step => {
                        let i = self.active.swap_remove(a);
                        self.screen[i].active = false;
                        self.multipliers[i] = 0.0;
                    }
                    _ => {
                        if !soft {
                            self.factor_entering(p, norm2, curvature);
                        }
                        self.active.push(p);
                        self.screen[p].active = true;
                        break;
                    }
                }
            }
        }
    }
}

impl LeastDistanceQp {
    /// For hard constraints only: `u = -(C_A C_A^T)^-1 C_A c_p` into `coupling` and
    /// `z = c_p + C_A^T u` (the part of `c_p` orthogonal to the active rows) into `direction`,
    /// through a QR factorisation `C_A^T = Q R` by modified Gram-Schmidt, reorthogonalised:
    /// the conditioning of the rows themselves, not of their Gram matrix. False if the active
    /// rows are numerically dependent (never by construction).
    fn direction_from_qr(&mut self, p: usize) -> bool {
        with_count!(self.n, |count| self.direction_from_qr_for(p, count))
    }

    /// [`direction_from_qr`](Self::direction_from_qr) for `self.n == count.get()`: with n a constant the loops
    /// over a row unroll (the same arithmetic).
    #[inline(always)]
    fn direction_from_qr_for(&mut self, p: usize, count: impl Count) -> bool {
        let n = count.get();
        let k = self.active.len();
        let qr = &mut self.qr;
        // The factor of the longest run of active rows it already holds, then the others.
        let kept = qr
            .rows
            .iter()
            .zip(&self.active)
            .take_while(|(a, b)| a == b)
            .count();
        qr.rows.truncate(kept);
        qr.q.truncate(kept * n);
        qr.r.truncate(kept * (kept + 1) / 2);
        for a in kept..k {
            let i = self.active[a];
            let start = qr.r.len();
            resize_zeros(&mut qr.r, start + a);
            extend_copy(&mut qr.q, &self.rows[i * n..(i + 1) * n]);
            let (done, v) = qr.q.split_at_mut(a * n);
            let v = &mut v[..n];
            let norm = dot(v, v).sqrt();
            for _ in 0..2 {
                for b in 0..a {
                    let basis = &done[b * n..(b + 1) * n];
                    let h = dot(basis, v);
                    qr.r[start + b] += h;
                    for (x, &e) in v.iter_mut().zip(basis) {
                        *x -= h * e;
                    }
                }
            }
            let rest_norm = dot(v, v).sqrt();
            if rest_norm.is_nan() || rest_norm <= 1e-9 * norm {
                qr.q.truncate(a * n);
                qr.r.truncate(start);
                return false;
            }
            qr.r.push(rest_norm);
            v.iter_mut().for_each(|x| *x /= rest_norm);
            qr.rows.push(i);
        }
        // w = Q^T c_p, z = c_p - Q w (twice), then R r = w, u = -r.
        self.direction.clear();
        self.direction
            .extend_from_slice(&self.rows[p * n..(p + 1) * n]);
        self.coupling.clear();
        self.coupling.resize(k, 0.0);
        for _ in 0..2 {
            for a in 0..k {
                let basis = &qr.q[a * n..(a + 1) * n];
                let h = dot(basis, &self.direction[..n]);
                self.coupling[a] += h;
                for (x, &e) in self.direction[..n].iter_mut().zip(basis) {
                    *x -= h * e;
                }
            }
        }
        qr.projection.clear();
        qr.projection.extend_from_slice(&self.coupling);
        for a in (0..k).rev() {
            let mut sum = self.coupling[a];
            for b in (a + 1)..k {
                sum -= qr.r[b * (b + 1) / 2 + a] * self.coupling[b];
            }
            self.coupling[a] = sum / qr.r[a * (a + 1) / 2 + a];
        }
        self.coupling.iter_mut().for_each(|u| *u = -*u);
        true
    }

    /// Appends the entering constraint `p` to the QR factor of the active rows, which the last
    /// [`direction_from_qr`](Self::direction_from_qr) for `p` made whole: its
    /// orthogonalisation there (`w = Q^T c_p`, `z`) is the one the factorisation would
    /// repeat, the same arithmetic in the same order, so it is taken as it is. Left to the next
    /// factorisation (which then reports the dependence) where `z` fails the test. `norm2` and
    /// `rest_norm2` are `|c_p|^2` and `|z|^2` as the step computed them (a hard row's
    /// regularisation is 0), not formed a second time.
    fn factor_entering(&mut self, p: usize, norm2: f64, rest_norm2: f64) {
        let qr = &mut self.qr;
        if qr.rows.len() != self.active.len() {
            return;
        }
        let (norm, rest_norm) = (norm2.sqrt(), rest_norm2.sqrt());
        if rest_norm.is_nan() || rest_norm <= 1e-9 * norm {
            return;
        }
        qr.r.extend_from_slice(&qr.projection);
        qr.r.push(rest_norm);
        qr.q.extend(self.direction.iter().map(|x| x / rest_norm));
        qr.rows.push(p);
    }

    /// The Cholesky factor of `H_AA` into `gram`: of the longest run of active rows it already
    /// holds, then row by row of the others (each row of a Cholesky factor depends on the
    /// rows before it alone). False if `H_AA` is not positive definite. For `self.n ==
    /// count.get()`. Not inlined: its two callers run in the same soft solve, so one copy of
    /// its code serves both (a step whose caches went cold fetches it once).
    #[inline(never)]
    fn factor_gram(&mut self, count: impl Count) -> bool {
        let n = count.get();
        let k = self.active.len();
        let kept = self
            .gram_rows
            .iter()
            .zip(&self.active)
            .take_while(|(a, b)| a == b)
            .count();
        self.gram_rows.truncate(kept);
        self.gram.truncate(packed(kept, 0));
        for a in kept..k {
            let i = self.active[a];
            for &j in &self.active[..=a] {
                let (row_i, row_j) = (
                    &self.rows[i * n..(i + 1) * n],
                    &self.rows[j * n..(j + 1) * n],
                );
                self.gram.push(dot(row_i, row_j));
            }
            let diagonal = self.gram.len() - 1;
            self.gram[diagonal] += self.regularisation[i];
            if !cholesky_row(&mut self.gram, a) {
                self.gram.truncate(packed(a, 0));
                return false;
            }
            self.gram_rows.push(i);
        }
        true
    }

    /// With soft rows: `u = -H_AA^-1 H_Ap` for `H = C C^T + diag(r)` (positive definite: each
    /// soft row has its own slack) into `coupling`, and `z = c_p + C_A^T u` into `direction`.
    fn direction_from_gram(&mut self, p: usize) -> bool {
        with_count!(self.n, |count| self.direction_from_gram_for(p, count))
    }

    /// [`direction_from_gram`](Self::direction_from_gram) for `self.n == count.get()`: with n a constant the loops
    /// over a row unroll (the same arithmetic).
    #[inline(always)]
    fn direction_from_gram_for(&mut self, p: usize, count: impl Count) -> bool {
        let n = count.get();
        let k = self.active.len();
        if !self.factor_gram(count) {
            return false;
        }
        self.coupling.clear();
        let row_p = &self.rows[p * n..(p + 1) * n];
        for &i in &self.active {
            self.coupling
                .push(-dot(&self.rows[i * n..(i + 1) * n], row_p));
        }
        solve_packed(&self.gram, k, &mut self.coupling);
        self.direction.clear();
        self.direction
            .extend_from_slice(&self.rows[p * n..(p + 1) * n]);
        for (&i, &u) in self.active.iter().zip(&self.coupling) {
            let row = &self.rows[i * n..(i + 1) * n];
            for (z, &c) in self.direction[..n].iter_mut().zip(row) {
                *z += u * c;
            }
        }
        true
    }
}

/// `a . b` over their common length, summed in order from `-0.0` (the arithmetic of
/// `Iterator::sum`, bit for bit), four products a round: the rounds' loop costs a quarter of
/// the element-wise one, and the sum's order, hence its rounding, is kept. The arms' joint
/// counts (7, 6) take a loop of constant length, inlined and unrolled (a call would cost a
/// third of the products): the same sums in the same order. Other lengths take one shared
/// copy of the rounds' loop ([`dot_of_any_length`]), not one at every site.
#[inline]
pub(crate) fn dot(a: &[f64], b: &[f64]) -> f64 {
    let len = a.len().min(b.len());
    let (a, b) = (&a[..len], &b[..len]);
    match len {
        7 => dot_of_length::<7>(a, b),
        6 => dot_of_length::<6>(a, b),
        _ => dot_of_any_length(a, b),
    }
}

/// [`dot`] of two slices of the same length, any: out of line, so that the sites whose length
/// is known only when running share one copy of its loops.
#[inline(never)]
fn dot_of_any_length(a: &[f64], b: &[f64]) -> f64 {
    let mut sum = -0.0;
    let (a4, b4) = (a.chunks_exact(4), b.chunks_exact(4));
    let (a_rest, b_rest) = (a4.remainder(), b4.remainder());
    for (x, y) in a4.zip(b4) {
        sum += x[0] * y[0];
        sum += x[1] * y[1];
        sum += x[2] * y[2];
        sum += x[3] * y[3];
    }
    for (x, y) in a_rest.iter().zip(b_rest) {
        sum += x * y;
    }
    sum
}

/// [`dot`] of two slices of length `N`, summed in order from `-0.0`.
#[inline(always)]
fn dot_of_length<const N: usize>(a: &[f64], b: &[f64]) -> f64 {
    let (a, b) = (&a[..N], &b[..N]);
    let mut sum = -0.0;
    for i in 0..N {
        sum += a[i] * b[i];
    }
    sum
}

/// A count known when compiling (`Fixed`, for the arms' joint counts: loops over it unroll)
/// or only when running (`AnyCount`): one body of code serves both.
pub(crate) trait Count: Copy {
    fn get(self) -> usize;
}

#[derive(Clone, Copy)]
pub(crate) struct Fixed<const N: usize>;

impl<const N: usize> Count for Fixed<N> {
    #[inline(always)]
    fn get(self) -> usize {
        N
    }
}

#[derive(Clone, Copy)]
pub(crate) struct AnyCount(pub usize);

/// `$body` with `$count` the joint count `$n` as a [`Count`]: the arms' counts (7 and 6) as
/// constants ([`Fixed`]), so that the body's loops over a row unroll, any other at run time
/// ([`AnyCount`]). The one place that says which counts are compiled as constants.
macro_rules! with_count {
    ($n:expr, |$count:ident| $body:expr) => {
        match $n {
            7 => {
                let $count = $crate::step::qp::Fixed::<7>;
                $body
            }
            6 => {
                let $count = $crate::step::qp::Fixed::<6>;
                $body
            }
            n => {
                let $count = $crate::step::qp::AnyCount(n);
                $body
            }
        }
    };
}
pub(crate) use with_count;

impl Count for AnyCount {
    #[inline(always)]
    fn get(self) -> usize {
        self.0
    }
}

/// Index of `(i, j)`, `j <= i`, in a packed lower triangle.
fn packed(i: usize, j: usize) -> usize {
    i * (i + 1) / 2 + j
}

/// Row `i` of the Cholesky factor `L L^T` of a packed lower triangle, in place, the rows
/// before it factored already; false if the matrix is not positive definite.
fn cholesky_row(a: &mut [f64], i: usize) -> bool {
    for j in 0..=i {
        let mut sum = a[packed(i, j)];
        for l in 0..j {
            sum -= a[packed(i, l)] * a[packed(j, l)];
        }
        if i == j {
            if sum.is_nan() || sum <= 0.0 {
                return false;
            }
            a[packed(i, i)] = sum.sqrt();
        } else {
            a[packed(i, j)] = sum / a[packed(j, j)];
        }
    }
    true
}

/// Solves `L L^T y = y` in place with the packed factor of [`cholesky_row`].
fn solve_packed(l: &[f64], k: usize, y: &mut [f64]) {
    for i in 0..k {
        let mut sum = y[i];
        for j in 0..i {
            sum -= l[packed(i, j)] * y[j];
        }
        y[i] = sum / l[packed(i, i)];
    }
    for i in (0..k).rev() {
        let mut sum = y[i];
        for j in (i + 1)..k {
            sum -= l[packed(j, i)] * y[j];
        }
        y[i] = sum / l[packed(i, i)];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unconstrained_optimum_is_x0() {
        let mut qp = LeastDistanceQp::default();
        qp.reset(2);
        qp.push(&[1.0, 0.0], -1.0);
        let mut x = Vec::new();
        assert_eq!(qp.solve(&[0.5, 0.5], &mut x), QpOutcome::Solved);
        assert_eq!(x, vec![0.5, 0.5]);
    }

    #[test]
    fn projection_onto_a_half_plane_and_a_corner() {
        let mut qp = LeastDistanceQp::default();
        qp.reset(2);
        qp.push(&[1.0, 1.0], 2.0);
        let mut x = Vec::new();
        assert_eq!(qp.solve(&[0.0, 0.0], &mut x), QpOutcome::Solved);
        assert!((x[0] - 1.0).abs() < 1e-15 && (x[1] - 1.0).abs() < 1e-15);
        // Add x <= 0.5: the corner (0.5, 1.5).
        qp.push_bound(0, -1.0, -0.5);
        assert_eq!(qp.solve(&[0.0, 0.0], &mut x), QpOutcome::Solved);
        assert!(
            (x[0] - 0.5).abs() < 1e-15 && (x[1] - 1.5).abs() < 1e-15,
            "{x:?}"
        );
    }

    #[test]
    fn contradictory_bounds_are_infeasible_and_softening_finds_the_middle() {
        let mut qp = LeastDistanceQp::default();
        qp.reset(1);
        qp.push(&[1.0], 1.0); // x >= 1
        qp.push(&[-1.0], 1.0); // x <= -1
        let mut x = Vec::new();
        assert_eq!(qp.solve(&[0.3], &mut x), QpOutcome::Infeasible);
        qp.soften(0, 1e-6);
        qp.soften(1, 1e-6);
        assert_eq!(qp.solve(&[0.3], &mut x), QpOutcome::Solved);
        assert!(x[0].abs() < 1e-6, "{x:?}");
    }

    #[test]
    fn a_softened_resolve_from_the_infeasible_active_set_finds_the_cold_optimum() {
        // x + y >= 2 and x - y >= 1 (soft once softened) against the hard bounds x <= 0.5,
        // y <= 0.2, y >= -0.2: infeasible; the soft optimum from the hard solve's last active
        // set is the one a solve from the start finds.
        let mut qp = LeastDistanceQp::default();
        qp.reset(2);
        qp.push_bound(0, -1.0, -0.5);
        qp.push_bound(1, -1.0, -0.2);
        qp.push_bound(1, 1.0, -0.2);
        qp.push(&[1.0, 1.0], 2.0);
        qp.push(&[1.0, -1.0], 1.0);
        let x0 = [0.1, 0.0];
        let mut x = Vec::new();
        assert_eq!(qp.solve(&x0, &mut x), QpOutcome::Infeasible);
        assert!(!qp.active.is_empty());
        for i in 3..5 {
            qp.soften(i, 1e-6);
        }
        let mut cold = qp.clone();
        let (mut warm_x, mut cold_x) = (Vec::new(), Vec::new());
        assert_eq!(
            qp.resolve_with_rows(&x0, &mut warm_x, &mut NoDeferredRows),
            QpOutcome::Solved
        );
        assert_eq!(cold.solve(&x0, &mut cold_x), QpOutcome::Solved);
        assert!((warm_x[0] - 0.5).abs() < 1e-5, "{warm_x:?}");
        for (a, b) in warm_x.iter().zip(&cold_x) {
            assert!((a - b).abs() < 1e-12, "{warm_x:?} {cold_x:?}");
        }
    }

    /// Rows kept aside and built on demand, with the Cauchy-Schwarz bound and no closer one.
    struct Stored {
        rows: Vec<Vec<f64>>,
        built: usize,
    }

    impl DeferredRows for Stored {
        fn moved_to(&mut self, x: &[f64]) -> f64 {
            dot(x, x).sqrt() * (1.0 + SKIP_ROUNDING)
        }

        fn shortfall_bound(&self, _: usize, _: f64) -> f64 {
            f64::INFINITY
        }

        fn build(&mut self, i: usize, out: &mut [f64]) {
            out.copy_from_slice(&self.rows[i]);
            self.built += 1;
        }
    }

    #[test]
    fn deferred_rows_give_the_same_bits_and_far_ones_are_never_built() {
        // Five rows that bind or nearly do around (1, 2, -1), and forty that hold by a margin
        // of at least 10 within reach of the answer.
        let mut rows: Vec<(Vec<f64>, f64)> = vec![
            (vec![1.0, 0.5, 0.0], 2.0),
            (vec![0.0, 1.0, -0.3], 2.5),
            (vec![-0.2, 0.0, -1.0], 1.0),
            (vec![1.0, 1.0, 1.0], 1.9),
            (vec![0.7, -0.1, 0.2], 0.2),
        ];
        for k in 0..40 {
            let angle = 0.7 * k as f64;
            rows.push((vec![angle.cos(), angle.sin(), 0.3], -13.0 - k as f64));
        }
        let size = |row: &[f64]| dot(row, row).sqrt() * (1.0 + SKIP_ROUNDING);
        let x0 = [0.0; 3];
        let mut given = LeastDistanceQp::default();
        given.reset(3);
        let mut deferred = LeastDistanceQp::default();
        deferred.reset(3);
        for (row, lower) in &rows {
            given.push(row, *lower);
            deferred.push_deferred(*lower, size(row));
        }
        let mut stored = Stored {
            rows: rows.iter().map(|(row, _)| row.clone()).collect(),
            built: 0,
        };
        let (mut x, mut y) = (Vec::new(), Vec::new());
        assert_eq!(given.solve(&x0, &mut x), QpOutcome::Solved);
        assert_eq!(
            deferred.solve_with_rows(&x0, &mut y, &mut stored),
            QpOutcome::Solved
        );
        let bits = |v: &[f64]| v.iter().map(|a| a.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&x), bits(&y), "{x:?} {y:?}");
        assert!(given.shortfall(0, &x) <= FEASIBILITY_TOLERANCE);
        assert!(stored.built <= 5, "{} rows built", stored.built);
    }

    #[test]
    fn a_dropped_constraint_is_released() {
        // From (0, 0): first x >= 1 is added; then x + y >= 3 with y <= 1 forces x = 2: the
        // first constraint ends inactive (its multiplier released).
        let mut qp = LeastDistanceQp::default();
        qp.reset(2);
        qp.push(&[1.0, 0.0], 1.0);
        qp.push(&[1.0, 1.0], 3.0);
        qp.push_bound(1, -1.0, -1.0);
        let mut x = Vec::new();
        assert_eq!(qp.solve(&[0.0, 0.0], &mut x), QpOutcome::Solved);
        assert!(
            (x[0] - 2.0).abs() < 1e-14 && (x[1] - 1.0).abs() < 1e-14,
            "{x:?}"
        );
    }
}
