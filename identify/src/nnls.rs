//! Non-negative least squares (Lawson and Hanson's active-set method), on the normal
//! equations: identification problems here have many rows and a handful of columns.
use nalgebra::{DMatrix, DVector};

use crate::IdentifyError;

/// `argmin ‖A x − b‖` subject to `x_i >= 0` for the columns marked `constrained` (the
/// others are free), from the Gram matrix `G = AᵀA` and `c = Aᵀb`.
///
/// Columns are scaled to a unit diagonal first so nearly collinear plays do not decide the
/// tolerance.
pub fn nnls_normal(
    g: &DMatrix<f64>,
    c: &DVector<f64>,
    constrained: &[bool],
) -> Result<DVector<f64>, IdentifyError> {
    let n = c.len();
    let d: Vec<f64> = (0..n)
        .map(|i| {
            let v = g[(i, i)];
            if v > 0.0 {
                1.0 / v.sqrt()
            } else {
                0.0
            }
        })
        .collect();
    if let Some(i) = d.iter().position(|&s| s == 0.0) {
        return Err(IdentifyError::Singular(format!(
            "regressor {i} is zero over the whole record"
        )));
    }
    let gs = DMatrix::from_fn(n, n, |i, j| g[(i, j)] * d[i] * d[j]);
    let cs = DVector::from_fn(n, |i, _| c[i] * d[i]);
    let tol = 1e-12 * (1.0 + cs.amax());
    // Free variables are always in the passive set.
    let mut passive: Vec<bool> = constrained.iter().map(|&k| !k).collect();
    let mut x = DVector::zeros(n);
    let solve = |passive: &[bool]| -> Result<DVector<f64>, IdentifyError> {
        let idx: Vec<usize> = (0..n).filter(|&i| passive[i]).collect();
        let mut s = DVector::zeros(n);
        if idx.is_empty() {
            return Ok(s);
        }
        let m = DMatrix::from_fn(idx.len(), idx.len(), |a, b| gs[(idx[a], idx[b])]);
        let r = DVector::from_fn(idx.len(), |a, _| cs[idx[a]]);
        let sol = m
            .clone()
            .cholesky()
            .map(|ch| ch.solve(&r))
            .or_else(|| m.lu().solve(&r))
            .ok_or_else(|| {
                IdentifyError::Singular(
                    "the regressors are linearly dependent (two plays move together over the whole record)".into(),
                )
            })?;
        for (a, &i) in idx.iter().enumerate() {
            s[i] = sol[a];
        }
        Ok(s)
    };
    if passive.iter().any(|&p| p) {
        x = solve(&passive)?;
        // Free variables only: the start is their unconstrained solution.
        for i in 0..n {
            if constrained[i] {
                x[i] = 0.0;
            }
        }
    }
    for _outer in 0..(3 * n + 10) {
        let w = &cs - &gs * &x;
        let candidate = (0..n)
            .filter(|&i| constrained[i] && !passive[i])
            .max_by(|&a, &b| w[a].total_cmp(&w[b]));
        let Some(j) = candidate else { break };
        if w[j] <= tol {
            break;
        }
        passive[j] = true;
        for _inner in 0..(3 * n + 10) {
            let s = solve(&passive)?;
            let bad: Vec<usize> = (0..n)
                .filter(|&i| passive[i] && constrained[i] && s[i] <= 0.0)
                .collect();
            if bad.is_empty() {
                x = s;
                break;
            }
            let alpha = bad
                .iter()
                .map(|&i| x[i] / (x[i] - s[i]))
                .fold(f64::INFINITY, f64::min);
            x += (s - &x) * alpha;
            for i in 0..n {
                if constrained[i] && passive[i] && x[i] <= tol {
                    passive[i] = false;
                    x[i] = 0.0;
                }
            }
        }
    }
    Ok(DVector::from_fn(n, |i, _| x[i] * d[i]))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn normal(a: &DMatrix<f64>, b: &DVector<f64>) -> (DMatrix<f64>, DVector<f64>) {
        (a.transpose() * a, a.transpose() * b)
    }

    #[test]
    fn matches_least_squares_when_the_constraints_are_inactive() {
        let a = DMatrix::from_row_slice(4, 2, &[1.0, 0.0, 0.0, 1.0, 1.0, 1.0, 2.0, 1.0]);
        let x_true = DVector::from_vec(vec![2.0, 3.0]);
        let b = &a * &x_true;
        let (g, c) = normal(&a, &b);
        let x = nnls_normal(&g, &c, &[true, true]).unwrap();
        assert!((x - x_true).amax() < 1e-10);
    }

    #[test]
    fn clamps_a_negative_coefficient_to_zero_and_refits_the_rest() {
        // b = 2 a0 − 1 a1 exactly; with a1 >= 0 the best is a1 = 0 and a0 the projection.
        let a = DMatrix::from_row_slice(3, 2, &[1.0, 0.0, 1.0, 1.0, 0.0, 1.0]);
        let b = DVector::from_vec(vec![2.0, 1.0, -1.0]);
        let (g, c) = normal(&a, &b);
        let x = nnls_normal(&g, &c, &[true, true]).unwrap();
        assert!((x[0] - 1.5).abs() < 1e-12 && x[1] == 0.0, "{x}");
        // A free second coefficient takes its negative value.
        let x = nnls_normal(&g, &c, &[true, false]).unwrap();
        assert!(
            (x[0] - 2.0).abs() < 1e-10 && (x[1] + 1.0).abs() < 1e-10,
            "{x}"
        );
    }

    #[test]
    fn refuses_a_zero_column() {
        let a = DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 1.0, 0.0]);
        let b = DVector::from_vec(vec![1.0, 1.0]);
        let (g, c) = normal(&a, &b);
        assert!(matches!(
            nnls_normal(&g, &c, &[true, true]),
            Err(IdentifyError::Singular(_))
        ));
    }
}
