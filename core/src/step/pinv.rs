//! Damped least-squares pseudo-inverses (`docs/step.md`, section 5) on small dense row-major
//! matrices, and the escape stack's SVD ([`OrthogonalRows`]). The buffers live in
//! [`super::StepData`], so a warm step allocates nothing here but the rare eigenvalue problem
//! above 3×3 ([`smallest_eigenvalue`]).

use super::qp::{with_count, Count};

/// `v.resize(len, 0.0)`, out of line: one copy of the resize (its fill and its rare growth)
/// serves every buffer of the step, where an inlined copy at each of them cost cache lines
/// that a step whose caches went cold between two messages fetches again.
#[inline(never)]
pub(crate) fn resize_zeros(v: &mut Vec<f64>, len: usize) {
    v.resize(len, 0.0);
}

/// `v.extend_from_slice(from)`, out of line for the same reason as [`resize_zeros`].
#[inline(never)]
pub(crate) fn extend_copy(v: &mut Vec<f64>, from: &[f64]) {
    v.extend_from_slice(from);
}

/// A small dense matrix, row-major, whose buffer keeps its capacity across resizes.
#[derive(Debug, Clone, Default)]
pub(crate) struct Mat {
    pub rows: usize,
    pub cols: usize,
    pub data: Vec<f64>,
}

impl Mat {
    /// Resizes to `rows × cols`, all zeros, reusing the buffer.
    pub fn reset(&mut self, rows: usize, cols: usize) {
        self.rows = rows;
        self.cols = cols;
        self.data.clear();
        // Empty row sets (no pair near an obstacle) skip the call.
        if rows * cols > 0 {
            resize_zeros(&mut self.data, rows * cols);
        }
    }

    #[inline]
    pub fn at(&self, i: usize, j: usize) -> f64 {
        self.data[i * self.cols + j]
    }

    #[inline]
    pub fn set(&mut self, i: usize, j: usize, v: f64) {
        self.data[i * self.cols + j] = v;
    }

    #[inline]
    pub fn row(&self, i: usize) -> &[f64] {
        &self.data[i * self.cols..(i + 1) * self.cols]
    }

    #[inline]
    pub fn row_mut(&mut self, i: usize) -> &mut [f64] {
        let c = self.cols;
        &mut self.data[i * c..(i + 1) * c]
    }

    /// `out = self * x`.
    pub fn mul_vec(&self, x: &[f64], out: &mut [f64]) {
        for (i, o) in out.iter_mut().enumerate().take(self.rows) {
            *o = dot(self.row(i), x);
        }
    }

    /// `out = self * other`.
    #[cfg(test)]
    pub fn mul_to(&self, other: &Mat, out: &mut Mat) {
        out.reset(self.rows, other.cols);
        for i in 0..self.rows {
            for k in 0..self.cols {
                let a = self.at(i, k);
                if a == 0.0 {
                    continue;
                }
                let orow = other.row(k);
                for (o, &b) in out.row_mut(i).iter_mut().zip(orow) {
                    *o += a * b;
                }
            }
        }
    }

    /// `self -= left * right`.
    #[cfg(test)]
    pub fn sub_mul(&mut self, left: &Mat, right: &Mat) {
        for i in 0..self.rows {
            for k in 0..left.cols {
                let a = left.at(i, k);
                if a == 0.0 {
                    continue;
                }
                let rrow = right.row(k);
                for (o, &b) in self.row_mut(i).iter_mut().zip(rrow) {
                    *o -= a * b;
                }
            }
        }
    }

    pub fn copy_from(&mut self, other: &Mat) {
        self.rows = other.rows;
        self.cols = other.cols;
        self.data.clear();
        extend_copy(&mut self.data, &other.data);
    }
}

#[inline]
pub(crate) fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Scratch and result of one damped pseudo-inverse.
#[derive(Debug, Clone, Default)]
pub(crate) struct Dls {
    gram: Mat,
    work: Mat,
    /// Whether the last [`Dls::factor`] used the r×r form, and succeeded.
    wide: bool,
    factored: bool,
    /// `lambda^2` of the last factor.
    lambda2: f64,
    /// A tall matrix's columns, each contiguous (column-major copy).
    columns: Vec<f64>,
    /// `Q = L^-1 M` of a wide matrix ([`Dls::null_space_left`]).
    whitened: Mat,
    /// `dls(M)`, `cols × rows` of the matrix given to [`Dls::compute`] (the step applies the
    /// factor instead; the explicit form is for the tests).
    #[cfg(test)]
    pub pinv: Mat,
}

impl Dls {
    /// Computes `pinv = dls(m)` with the Nakamura/Maciejewski schedule
    /// `lambda^2 = (1 - (s_min/eps)^2) lambda_max^2` when `s_min < eps`, else 0, and returns
    /// `lambda`. The r×r form is used when `m` has no more rows than columns, the c×c form
    /// otherwise. A non-positive-definite system (only possible with non-finite input) leaves
    /// NaN in `pinv`, which the step turns into `Stuck`.
    #[cfg(test)]
    pub fn compute(&mut self, m: &Mat, lambda_max: f64, eps: f64) -> f64 {
        let lambda = self.factor(m, lambda_max, eps);
        self.explicit(m);
        lambda
    }

    /// Factors `G + lambda^2 I` for `m` (section 5 of `docs/step.md`) and returns `lambda`;
    /// [`Dls::apply`] and [`Dls::explicit`] then use the factor.
    pub fn factor(&mut self, m: &Mat, lambda_max: f64, eps: f64) -> f64 {
        self.factor_with_rank_bound(m, usize::MAX, lambda_max, eps)
    }

    /// As [`Dls::factor`] for a matrix known to have rank at most `rank_bound`: when that is
    /// below `min(rows, cols)`, `s_min` is 0 (up to rounding) and `lambda = lambda_max` without
    /// an eigenvalue problem.
    pub fn factor_with_rank_bound(
        &mut self,
        m: &Mat,
        rank_bound: usize,
        lambda_max: f64,
        eps: f64,
    ) -> f64 {
        let (r, c) = (m.rows, m.cols);
        self.factored = false;
        if r == 0 || c == 0 {
            return 0.0;
        }
        let wide = r <= c;
        self.wide = wide;
        let k = if wide { r } else { c };
        self.gram.reset(k, k);
        if !wide {
            // Column pairs of M become contiguous dot products (same sums, same order).
            self.columns.clear();
            resize_zeros(&mut self.columns, r * c);
            for (l, row) in m.data.chunks_exact(c).enumerate() {
                for (j, &v) in row.iter().enumerate() {
                    self.columns[j * r + l] = v;
                }
            }
        }
        for i in 0..k {
            for j in 0..=i {
                let g = if wide {
                    dot(m.row(i), m.row(j))
                } else {
                    dot(
                        &self.columns[i * r..(i + 1) * r],
                        &self.columns[j * r..(j + 1) * r],
                    )
                };
                self.gram.set(i, j, g);
                self.gram.set(j, i, g);
            }
        }
        // s_min >= eps exactly when G - eps^2 I is positive definite: one Cholesky settles the
        // common undamped case without an eigenvalue problem.
        self.work.copy_from(&self.gram);
        for i in 0..k {
            let g = self.work.at(i, i) - eps * eps;
            self.work.set(i, i, g);
        }
        let lambda2 = if rank_bound < k {
            lambda_max * lambda_max
        } else if cholesky_in_place(&mut self.work) {
            0.0
        } else {
            // G is a Gram matrix: an eigenvalue below 0 is rounding.
            let s_min = smallest_eigenvalue(&self.gram).max(0.0).sqrt();
            if s_min < eps {
                (1.0 - (s_min / eps).powi(2)) * lambda_max * lambda_max
            } else {
                0.0
            }
        };
        for i in 0..k {
            let g = self.gram.at(i, i) + lambda2;
            self.gram.set(i, i, g);
        }
        self.factored = cholesky_in_place(&mut self.gram);
        self.lambda2 = lambda2;
        lambda2.sqrt()
    }

    /// `out += dls(m) x` with the factor of the last [`Dls::factor`] of `m`; NaN if that
    /// failed (non-finite input).
    pub fn apply(&mut self, m: &Mat, x: &[f64], out: &mut [f64]) {
        if m.rows == 0 || m.cols == 0 {
            return;
        }
        if !self.factored {
            out.fill(f64::NAN);
            return;
        }
        let y = &mut self.work.data;
        y.clear();
        if self.wide {
            // M^T G^-1 x
            extend_copy(y, &x[..m.rows]);
            cholesky_solve(&self.gram, y);
            for (i, &yi) in y.iter().enumerate() {
                for (o, &mij) in out.iter_mut().zip(m.row(i)) {
                    *o += mij * yi;
                }
            }
        } else {
            // G^-1 M^T x
            resize_zeros(y, m.cols);
            for (i, &xi) in x.iter().enumerate().take(m.rows) {
                for (v, &mij) in y.iter_mut().zip(m.row(i)) {
                    *v += mij * xi;
                }
            }
            cholesky_solve(&self.gram, y);
            for (o, &v) in out.iter_mut().zip(y.iter()) {
                *o += v;
            }
        }
    }

    /// `out = left (I - dls(m) m)`: `left` projected into the null space of `m`, with the
    /// factor of the last [`Dls::factor`] of `m`; NaN if that failed.
    ///
    /// Both forms avoid forming `I - dls(M) M` (and its cancellation):
    /// - tall `m`, `G = M^T M + lambda^2 I`: `dls(M) M = G^-1 (G - lambda^2 I) = I - lambda^2 G^-1`,
    ///   so `left N = lambda^2 left G^-1` (G symmetric): one solve per row of `left`;
    /// - wide `m`, `G = M M^T + lambda^2 I = L L^T`: `dls(M) M = M^T G^-1 M = Q^T Q` with
    ///   `Q = L^-1 M` (made once, by forward substitution on the rows of `M`), so
    ///   `left N = left - (left Q^T) Q`: `2 r n` products per row of `left`, no solve.
    ///
    /// Kept out of line: inlined into `solve::solve` (as the compiler chose once the
    /// escape's SVD moved here) it cost the 1-obstacle step about 160 more instructions.
    #[inline(never)]
    pub fn null_space_left(&mut self, left: &Mat, m: &Mat, out: &mut Mat) {
        out.copy_from(left);
        if m.rows == 0 || m.cols == 0 {
            return;
        }
        if !self.factored {
            out.data.fill(f64::NAN);
            return;
        }
        if !self.wide {
            for i in 0..out.rows {
                let row = out.row_mut(i);
                cholesky_solve(&self.gram, row);
                for v in row.iter_mut() {
                    *v *= self.lambda2;
                }
            }
            return;
        }
        let (r, n) = (m.rows, m.cols);
        let q = &mut self.whitened;
        q.copy_from(m);
        for i in 0..r {
            let (done, rest) = q.data.split_at_mut(i * n);
            let row = &mut rest[..n];
            let l_row = &self.gram.data[i * r..(i + 1) * r];
            for (j, q_j) in done.chunks_exact(n).enumerate() {
                let l_ij = l_row[j];
                for (v, &x) in row.iter_mut().zip(q_j) {
                    *v -= l_ij * x;
                }
            }
            let d = l_row[i];
            for v in row.iter_mut() {
                *v /= d;
            }
        }
        let coefficients = &mut self.work.data;
        coefficients.clear();
        resize_zeros(coefficients, r);
        for row in out.data.chunks_exact_mut(n) {
            for (c, q_k) in coefficients.iter_mut().zip(q.data.chunks_exact(n)) {
                *c = dot(row, q_k);
            }
            for (q_k, &c) in q.data.chunks_exact(n).zip(coefficients.iter()) {
                for (v, &x) in row.iter_mut().zip(q_k) {
                    *v -= c * x;
                }
            }
        }
    }

    /// Writes `dls(m)` (`cols × rows`) into `pinv` with the factor of the last
    /// [`Dls::factor`] of `m`; NaN if that failed.
    #[cfg(test)]
    pub fn explicit(&mut self, m: &Mat) {
        let (r, c) = (m.rows, m.cols);
        self.pinv.reset(c, r);
        if r == 0 || c == 0 {
            return;
        }
        if !self.factored {
            self.pinv.data.fill(f64::NAN);
            return;
        }
        let k = self.gram.rows;
        let mut column = std::mem::take(&mut self.work.data);
        column.clear();
        resize_zeros(&mut column, k);
        if self.wide {
            // pinv = M^T G^-1 = (G^-1 M)^T: one solve per column of M.
            for j in 0..c {
                for (i, v) in column.iter_mut().enumerate() {
                    *v = m.at(i, j);
                }
                cholesky_solve(&self.gram, &mut column);
                for (i, &v) in column.iter().enumerate() {
                    self.pinv.set(j, i, v);
                }
            }
        } else {
            // pinv = G^-1 M^T: one solve per row of M.
            for l in 0..r {
                column.copy_from_slice(m.row(l));
                cholesky_solve(&self.gram, &mut column);
                for (i, &v) in column.iter().enumerate() {
                    self.pinv.set(i, l, v);
                }
            }
        }
        self.work.data = column;
    }
}

/// Two rows count as orthogonal when the cosine of their angle is at most this: a few units
/// of rounding, where one-sided Jacobi stops (LAPACK's `dgesvj` stops at `sqrt(n) eps`).
const ORTHOGONAL_COSINE: f64 = 1e-15;

/// A row whose norm is at most this fraction of the matrix's Frobenius norm is rounding left
/// by the rotations of a dependent row: it is not rotated further (its angle to the others is
/// noise, and chasing it would not converge).
const NEGLIGIBLE_ROW: f64 = 1e-15;

/// Sweeps over every pair of rows; quadratic convergence needs a handful for an arm's stack.
const MAX_SWEEPS: usize = 16;

/// The escape stack `E` (k×n) of the priority swap (section 6) as `U^T E = W` with mutually
/// orthogonal rows `w_i = sigma_i v_i^T` (an SVD `E = U W = sum_i sigma_i u_i v_i^T`, unsorted),
/// by one-sided Jacobi (Hestenes, 1958): plane rotations of pairs of rows until each pair
/// is orthogonal. The same rotations carry the targets along, `U^T t`, so the priority swap
/// needs neither `U` nor `V` nor a division by `sigma_i`. Rotating the rows themselves (not
/// their Gram matrix) keeps the small singular values to the rows' own accuracy. Allocates
/// nothing once its buffers have grown.
#[derive(Debug, Clone, Default)]
pub(crate) struct OrthogonalRows {
    /// `W`: row i is `sigma_i v_i^T`.
    pub rows: Mat,
    /// `U^T t`.
    pub target: Vec<f64>,
    /// `sigma_i^2 = |w_i|^2`.
    pub squared_norms: Vec<f64>,
}

impl OrthogonalRows {
    /// Orthogonalises the rows of `e`, carrying `t` (one entry per row) along; false (and
    /// nothing usable kept) if an entry of either is not finite.
    pub fn compute(&mut self, e: &Mat, t: &[f64]) -> bool {
        with_count!(e.cols, |count| self.compute_for(e, t, count))
    }

    /// [`compute`](Self::compute) for `e.cols == count.get()`: with n a constant the
    /// rotations' loops unroll (the same arithmetic).
    #[inline(always)]
    fn compute_for(&mut self, e: &Mat, t: &[f64], count: impl Count) -> bool {
        let (k, n) = (e.rows, count.get());
        if !e.data.iter().chain(t).all(|v| v.is_finite()) {
            return false;
        }
        self.rows.copy_from(e);
        self.target.clear();
        extend_copy(&mut self.target, &t[..k]);
        let negligible = NEGLIGIBLE_ROW * NEGLIGIBLE_ROW * dot(&e.data, &e.data);
        for _ in 0..MAX_SWEEPS {
            let mut rotated = false;
            for i in 0..k {
                for j in (i + 1)..k {
                    let (head, tail) = self.rows.data.split_at_mut(j * n);
                    let (row_i, row_j) = (&mut head[i * n..(i + 1) * n], &mut tail[..n]);
                    let (alpha, beta) = (dot(row_i, row_i), dot(row_j, row_j));
                    let gamma = dot(row_i, row_j);
                    if alpha <= negligible
                        || beta <= negligible
                        || gamma.abs() <= ORTHOGONAL_COSINE * (alpha * beta).sqrt()
                    {
                        continue;
                    }
                    rotated = true;
                    // The rotation that makes the pair's Gram matrix diagonal, by its smaller
                    // angle: tan solves tan^2 + 2 zeta tan - 1 = 0.
                    let zeta = (beta - alpha) / (2.0 * gamma);
                    let tan = zeta.signum() / (zeta.abs() + (1.0 + zeta * zeta).sqrt());
                    let cos = 1.0 / (1.0 + tan * tan).sqrt();
                    let sin = cos * tan;
                    for (x, y) in row_i.iter_mut().zip(row_j.iter_mut()) {
                        let (a, b) = (*x, *y);
                        *x = cos * a - sin * b;
                        *y = sin * a + cos * b;
                    }
                    let (a, b) = (self.target[i], self.target[j]);
                    self.target[i] = cos * a - sin * b;
                    self.target[j] = sin * a + cos * b;
                }
            }
            if !rotated {
                break;
            }
        }
        self.squared_norms.clear();
        self.squared_norms
            .extend(self.rows.data.chunks_exact(n.max(1)).map(|w| dot(w, w)));
        self.squared_norms.truncate(k);
        true
    }
}

/// The smallest eigenvalue of the symmetric matrix `a`, NaN for non-finite input: closed
/// forms up to 3×3 (`J_e`'s Gram matrix, the common case), nalgebra's symmetric QR above (an
/// avoidance stack near rank loss; the one allocation of a warm step outside the priority swap).
pub(crate) fn smallest_eigenvalue(a: &Mat) -> f64 {
    let k = a.rows;
    match k {
        0 => return f64::INFINITY,
        1 => return a.at(0, 0),
        2 => {
            let (p, q, s) = (a.at(0, 0), a.at(1, 1), a.at(0, 1));
            let mean = 0.5 * (p + q);
            let half = 0.5 * (p - q);
            return mean - half.hypot(s);
        }
        _ => {}
    }
    // nalgebra's QR iterates until convergence, which NaN never reaches.
    if !a.data.iter().all(|v| v.is_finite()) {
        return f64::NAN;
    }
    if k == 3 {
        return smallest_eigenvalue_3x3(a);
    }
    nalgebra::DMatrix::from_row_slice(k, k, &a.data)
        .symmetric_eigenvalues()
        .min()
}

/// Closed form for a symmetric 3×3 (the trigonometric solution of the characteristic cubic).
fn smallest_eigenvalue_3x3(a: &Mat) -> f64 {
    let (a00, a11, a22) = (a.at(0, 0), a.at(1, 1), a.at(2, 2));
    let (a01, a02, a12) = (a.at(0, 1), a.at(0, 2), a.at(1, 2));
    let off = a01 * a01 + a02 * a02 + a12 * a12;
    let mean = (a00 + a11 + a22) / 3.0;
    let (b00, b11, b22) = (a00 - mean, a11 - mean, a22 - mean);
    let p2 = b00 * b00 + b11 * b11 + b22 * b22 + 2.0 * off;
    if p2 <= 0.0 {
        return mean;
    }
    let p = (p2 / 6.0).sqrt();
    // det(B / p) / 2, clamped against rounding.
    let det = b00 * (b11 * b22 - a12 * a12) - a01 * (a01 * b22 - a12 * a02)
        + a02 * (a01 * a12 - b11 * a02);
    let r = (det / (2.0 * p * p * p)).clamp(-1.0, 1.0);
    let phi = r.acos() / 3.0;
    mean + 2.0 * p * (phi + 2.0 * std::f64::consts::FRAC_PI_3).cos()
}

/// Lower Cholesky factor `L` in place, its transpose mirrored into the upper triangle (so
/// both substitutions of [`cholesky_solve`] read rows); false if `a` is not positive definite.
fn cholesky_in_place(a: &mut Mat) -> bool {
    let k = a.rows;
    let data = &mut a.data[..k * k];
    for j in 0..k {
        // Rows before j are final; row j's first j entries are L's.
        let rest = &mut data[j * k..];
        let row_j = &mut rest[..k];
        let mut d = row_j[j];
        for &l in &row_j[..j] {
            d -= l * l;
        }
        // Positive and finite, as two comparisons (NaN fails both): `is_nan` and `is_infinite`
        // compiled to integer work on the bits.
        if !(d > 0.0 && d <= f64::MAX) {
            return false;
        }
        let d = d.sqrt();
        row_j[j] = d;
        // Column j below the diagonal: rows i > j, each against row j's first j entries.
        for i in (j + 1)..k {
            let row_i = &rest[(i - j) * k..(i - j + 1) * k];
            let mut v = row_i[j];
            for (&x, &y) in row_i[..j].iter().zip(&rest[..j]) {
                v -= x * y;
            }
            let l = v / d;
            rest[(i - j) * k + j] = l;
            rest[i] = l;
        }
    }
    true
}

/// Solves `L L^T x = b` in place with the factor of [`cholesky_in_place`].
fn cholesky_solve(l: &Mat, x: &mut [f64]) {
    let k = l.rows;
    let data = &l.data[..k * k];
    let x = &mut x[..k];
    for i in 0..k {
        let row = &data[i * k..(i + 1) * k];
        let mut v = x[i];
        for (&lij, &xj) in row[..i].iter().zip(&x[..i]) {
            v -= lij * xj;
        }
        x[i] = v / row[i];
    }
    for i in (0..k).rev() {
        // Row i's upper part is column i of L below the diagonal.
        let row = &data[i * k..(i + 1) * k];
        let mut v = x[i];
        for (&lji, &xj) in row[i + 1..].iter().zip(&x[i + 1..]) {
            v -= lji * xj;
        }
        x[i] = v / row[i];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mat(rows: usize, cols: usize, data: &[f64]) -> Mat {
        Mat {
            rows,
            cols,
            data: data.to_vec(),
        }
    }

    #[test]
    fn closed_form_3x3_matches_nalgebra() {
        let cases: [[f64; 9]; 4] = [
            [4.0, 1.0, 0.5, 1.0, 3.0, 0.3, 0.5, 0.3, 2.0],
            // rank 1: u u^T
            [1.0, 2.0, 3.0, 2.0, 4.0, 6.0, 3.0, 6.0, 9.0],
            [2.0, 0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0, 2.0],
            [1e-3, 2e-4, -1e-4, 2e-4, 0.5, 0.1, -1e-4, 0.1, 0.2],
        ];
        for data in cases {
            let expected = nalgebra::DMatrix::from_row_slice(3, 3, &data)
                .symmetric_eigenvalues()
                .min();
            let got = smallest_eigenvalue(&mat(3, 3, &data));
            assert!((got - expected).abs() < 1e-13, "{got} vs {expected}");
        }
    }

    #[test]
    fn orthogonal_rows_are_nalgebras_svd_with_the_targets_carried_along() {
        // Shapes of an arm's escape stack (up to one row per link, more rows than joints),
        // with two nearly parallel rows where the shape allows (a small singular value), and
        // two equal rows (a zero one).
        for (rows, cols, equal) in [
            (1, 7, false),
            (2, 7, false),
            (3, 7, false),
            (5, 6, false),
            (7, 7, false),
            (8, 7, false),
            (3, 7, true),
        ] {
            let mut m = mat(
                rows,
                cols,
                &(0..rows * cols)
                    .map(|i| ((i * 7 + rows) as f64 * 0.61).sin())
                    .collect::<Vec<_>>(),
            );
            if rows > 1 {
                for j in 0..cols {
                    let v = m.at(0, j) + if equal { 0.0 } else { 1e-3 * (j as f64).cos() };
                    m.set(1, j, v);
                }
            }
            let t: Vec<f64> = (0..rows).map(|i| (1.3 * i as f64).cos()).collect();
            let mut w = OrthogonalRows::default();
            assert!(w.compute(&m, &t));
            let svd = nalgebra::DMatrix::from_row_slice(rows, cols, &m.data).svd(false, false);
            let sigma_max = svd.singular_values.max();
            // The row norms are the singular values (and zeros where k > n or rows repeat).
            let mut ours: Vec<f64> = w.squared_norms.iter().map(|s| s.sqrt()).collect();
            ours.sort_by(|a, b| b.total_cmp(a));
            for (i, &sigma) in ours.iter().enumerate() {
                let expected = svd.singular_values.get(i).copied().unwrap_or(0.0);
                assert!(
                    (sigma - expected).abs() <= 1e-14 * sigma_max,
                    "{rows}×{cols}: sigma_{i} {sigma} vs {expected}"
                );
            }
            // Orthogonal rows, W^T W = E^T E, and W^T (U^T t) = E^T t.
            for i in 0..rows {
                for j in (i + 1)..rows {
                    let cosine = dot(w.rows.row(i), w.rows.row(j));
                    assert!(
                        cosine.abs() <= 1e-14 * sigma_max * sigma_max,
                        "{rows}×{cols}"
                    );
                }
            }
            for a in 0..cols {
                for b in 0..cols {
                    // Entry (a, b) of X^T X.
                    let gram = |x: &Mat| (0..rows).map(|i| x.at(i, a) * x.at(i, b)).sum::<f64>();
                    let (ours, theirs) = (gram(&w.rows), gram(&m));
                    assert!((ours - theirs).abs() < 1e-14, "{rows}×{cols}: ({a}, {b})");
                }
                let ours: f64 = (0..rows).map(|i| w.rows.at(i, a) * w.target[i]).sum();
                let theirs: f64 = (0..rows).map(|i| m.at(i, a) * t[i]).sum();
                assert!((ours - theirs).abs() < 1e-14, "{rows}×{cols}: E^T t[{a}]");
            }
        }
        let mut w = OrthogonalRows::default();
        assert!(!w.compute(&mat(1, 2, &[f64::NAN, 0.0]), &[1.0]));
    }

    #[test]
    fn jacobi_meets_lapack_where_nalgebras_svd_is_off() {
        // An iiwa14 escape stack from the seeded steps, where nalgebra 0.34's SVD gave the two
        // smallest squares as 4.8929e-9 and 7.5856e-13; LAPACK's by
        // `tools/escape_stack_svd_reference.py` (gesdd).
        let stack: [&[f64]; 6] = [
            &[-0.02339049920819377],
            &[0.01788935326175881, -0.06874395028987745],
            &[
                -0.26467703280103466,
                -0.0861222903042322,
                0.004434408571514781,
            ],
            &[
                0.2458076353993287,
                0.03430589394580341,
                -0.04227010285730862,
                0.039839560947494274,
            ],
            &[
                0.10995165497554286,
                0.5683660215096435,
                -0.08509237579968079,
                0.117536709652696,
                8.501807341132483e-5,
            ],
            &[
                0.7082194555766829,
                0.22138125036153075,
                -0.24436699863255568,
                -0.10696567286430603,
                0.0016027461564931955,
                0.006197996788351756,
            ],
        ];
        let lapack = [
            0.8584125671831468,
            0.2536278528608998,
            0.011564382346755062,
            0.002418175624359584,
            4.872191639727813e-09,
            7.553461239667671e-13,
        ];
        let mut e = Mat::default();
        e.reset(6, 7);
        for (i, row) in stack.iter().enumerate() {
            e.row_mut(i)[..row.len()].copy_from_slice(row);
        }
        let mut w = OrthogonalRows::default();
        assert!(w.compute(&e, &[0.5; 6]));
        let mut ours = w.squared_norms.clone();
        ours.sort_by(|a, b| b.total_cmp(a));
        for (got, expected) in ours.iter().zip(lapack) {
            assert!(
                (got - expected).abs() <= 1e-10 * expected,
                "{got:e} vs LAPACK's {expected:e}"
            );
        }
    }

    #[test]
    fn undamped_pinv_is_the_moore_penrose_inverse() {
        // Well conditioned 2×3: s_min above eps, so lambda = 0 and M M+ = I.
        let m = mat(2, 3, &[1.0, 0.0, 0.5, 0.0, 1.0, -0.5]);
        let mut dls = Dls::default();
        let lambda = dls.compute(&m, 0.05, 0.05);
        assert_eq!(lambda, 0.0);
        let mut prod = Mat::default();
        m.mul_to(&dls.pinv, &mut prod);
        for i in 0..2 {
            for j in 0..2 {
                let want = if i == j { 1.0 } else { 0.0 };
                assert!((prod.at(i, j) - want).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn the_rank_bound_shortcut_agrees_with_the_eigenvalue() {
        // 5×7 of rank 4 (B C with B 5×4, C 4×7): the shortcut and the eigenvalue give the same
        // damping, and so the same pseudo-inverse.
        let b = nalgebra::DMatrix::from_fn(5, 4, |i, j| ((i * 4 + j) as f64 * 0.7).sin());
        let c = nalgebra::DMatrix::from_fn(4, 7, |i, j| ((i * 7 + j) as f64 * 1.3).cos());
        let product = b * c;
        let m = mat(5, 7, product.transpose().as_slice());
        let (mut full, mut shortcut) = (Dls::default(), Dls::default());
        let lambda_full = full.compute(&m, 0.05, 0.05);
        let lambda_short = shortcut.factor_with_rank_bound(&m, 4, 0.05, 0.05);
        shortcut.explicit(&m);
        assert!((lambda_full - 0.05).abs() < 1e-9, "{lambda_full}");
        assert_eq!(lambda_short, 0.05);
        for (x, y) in full.pinv.data.iter().zip(&shortcut.pinv.data) {
            assert!((x - y).abs() < 1e-6 * (1.0 + x.abs()), "{x} vs {y}");
        }
    }

    #[test]
    fn closed_form_null_spaces_match_the_explicit_one() {
        // 9×4 tall and 3×4 wide matrices, damped (rank 2) and undamped (full rank):
        // lambda^2 L G^-1 (tall) and L - (L Q^T) Q (wide) against L - (L M+) M with the
        // explicit pseudo-inverse.
        let left = nalgebra::DMatrix::from_fn(3, 4, |i, j| ((i * 4 + j) as f64 * 0.9).sin());
        let full = nalgebra::DMatrix::from_fn(9, 4, |i, j| {
            f64::from(u8::from(i % 4 == j)) + 0.2 * ((i * 4 + j) as f64 * 0.37).cos()
        });
        let b = nalgebra::DMatrix::from_fn(9, 2, |i, j| ((i * 2 + j) as f64 * 0.7).sin());
        let c = nalgebra::DMatrix::from_fn(2, 4, |i, j| ((i * 4 + j) as f64 * 1.3).cos());
        let to_mat =
            |d: &nalgebra::DMatrix<f64>| mat(d.nrows(), d.ncols(), d.transpose().as_slice());
        let l = to_mat(&left);
        let rank_two = b * c;
        for (m, damped) in [
            (to_mat(&full), false),
            (to_mat(&rank_two), true),
            (to_mat(&full.rows(0, 3).into_owned()), false),
            (to_mat(&rank_two.rows(2, 3).into_owned()), true),
        ] {
            let mut dls = Dls::default();
            let lambda = dls.compute(&m, 0.05, 0.05);
            assert_eq!(lambda > 0.0, damped, "{lambda}");
            let mut expected = Mat::default();
            let mut tmp = Mat::default();
            l.mul_to(&dls.pinv, &mut tmp);
            expected.copy_from(&l);
            expected.sub_mul(&tmp, &m);
            let mut got = Mat::default();
            dls.null_space_left(&l, &m, &mut got);
            for (x, y) in got.data.iter().zip(&expected.data) {
                assert!((x - y).abs() < 1e-12, "{x} vs {y}");
            }
        }
    }

    #[test]
    fn tall_rank_deficient_matrix_gets_full_damping() {
        // 3×2 of rank 1: the c×c form, s_min = 0, lambda = lambda_max.
        let m = mat(3, 2, &[1.0, 2.0, 2.0, 4.0, 3.0, 6.0]);
        let mut dls = Dls::default();
        let lambda = dls.compute(&m, 0.1, 0.05);
        assert!((lambda - 0.1).abs() < 1e-12);
        assert!(dls.pinv.data.iter().all(|v| v.is_finite()));
    }
}
