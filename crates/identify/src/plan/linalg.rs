//! The small dense kernels of the exchange: rank-r updates of `log det M` and `trace(M⁻¹ W)`
//! for one candidate block, on fixed-size stack arrays (p ≤ 64 parameters, r ≤ 6 rows).

use faer::Mat;

pub(super) fn argmax(v: &[f64]) -> Option<usize> {
    let (k, best) = v.iter().enumerate().fold((0, f64::NEG_INFINITY), |b, (k, &x)| if x > b.1 { (k, x) } else { b });
    best.is_finite().then_some(k)
}

/// `m += sign · BᵀB` for a rows × p row-major block.
pub(super) fn add_outer(m: &mut Mat<f64>, b: &[f64], rows: usize, p: usize, sign: f64) {
    for r in 0..rows {
        let row = &b[r * p..(r + 1) * p];
        for i in 0..p {
            let bi = sign * row[i];
            if bi == 0.0 {
                continue;
            }
            for j in 0..p {
                m[(i, j)] += bi * row[j];
            }
        }
    }
}

pub(super) fn to_rows(m: &Mat<f64>) -> Vec<f64> {
    let p = m.nrows();
    (0..p * p).map(|k| m[(k / p, k % p)]).collect()
}

/// `trace((I + sign · B A Bᵀ)⁻¹ B C Bᵀ)` for a rows × p block (the change of `trace(M⁻¹ W)` when
/// `sign · BᵀB` is added, negated for additions); NaN when the small matrix is singular.
pub(super) fn trace_update(a: &[f64], c: &[f64], b: &[f64], rows: usize, p: usize, sign: f64) -> f64 {
    let mut ba = [[0.0f64; 64]; 6];
    let mut bc = [[0.0f64; 64]; 6];
    if p > 64 || rows > 6 {
        return f64::NAN;
    }
    for r in 0..rows {
        let br = &b[r * p..(r + 1) * p];
        for j in 0..p {
            let (mut sa, mut sc) = (0.0, 0.0);
            for (k, &bk) in br.iter().enumerate() {
                sa += bk * a[k * p + j];
                sc += bk * c[k * p + j];
            }
            ba[r][j] = sa;
            bc[r][j] = sc;
        }
    }
    // S = I + sign·B A Bᵀ, T = B C Bᵀ (both r × r, symmetric).
    let mut s = [[0.0f64; 6]; 6];
    let mut t = [[0.0f64; 6]; 6];
    for r in 0..rows {
        for q in 0..rows {
            let br = &b[q * p..(q + 1) * p];
            s[r][q] =
                sign * ba[r][..p].iter().zip(br).map(|(u, v)| u * v).sum::<f64>() + if r == q { 1.0 } else { 0.0 };
            t[r][q] = bc[r][..p].iter().zip(br).map(|(u, v)| u * v).sum::<f64>();
        }
    }
    // trace(S⁻¹ T): Gaussian elimination of S against T.
    for col in 0..rows {
        let piv = s[col][col];
        if !(piv.abs() > 1e-300) {
            return f64::NAN;
        }
        for r in 0..rows {
            if r == col {
                continue;
            }
            let f = s[r][col] / piv;
            if f == 0.0 {
                continue;
            }
            for q in 0..rows {
                s[r][q] -= f * s[col][q];
                t[r][q] -= f * t[col][q];
            }
        }
    }
    (0..rows).map(|r| t[r][r] / s[r][r]).sum()
}

/// `log det(I + sign · X ᵀX)` with `X = L⁻¹ Bᵀ`, i.e. the change of `log det M` when
/// `sign · BᵀB` is added; −∞ when the result is not positive definite.
pub(super) fn log_det_update(l: &[f64], b: &[f64], rows: usize, p: usize, sign: f64) -> f64 {
    let mut x = [[0.0f64; 64]; 6];
    if p > 64 || rows > 6 {
        return f64::NEG_INFINITY;
    }
    for r in 0..rows {
        let xr = &mut x[r];
        for i in 0..p {
            let mut s = b[r * p + i];
            for k in 0..i {
                s -= l[i * p + k] * xr[k];
            }
            xr[i] = s / l[i * p + i];
        }
    }
    let mut a = [[0.0f64; 6]; 6];
    for r in 0..rows {
        for c in 0..=r {
            let d: f64 = x[r][..p].iter().zip(&x[c][..p]).map(|(u, v)| u * v).sum();
            a[r][c] = sign * d + if r == c { 1.0 } else { 0.0 };
        }
    }
    // Cholesky of the small SPD matrix: log det = 2 Σ log l_ii.
    let mut ld = 0.0;
    for i in 0..rows {
        for j in 0..=i {
            let s = a[i][j] - a[i][..j].iter().zip(&a[j][..j]).map(|(u, v)| u * v).sum::<f64>();
            if i == j {
                if !(s > 0.0) {
                    return f64::NEG_INFINITY;
                }
                a[i][i] = s.sqrt();
                ld += 2.0 * a[i][i].ln();
            } else {
                a[i][j] = s / a[j][j];
            }
        }
    }
    ld
}
