//! The continuous Lyapunov equation P A + A^T P = -Q (eq 46, with A = Ax of eq 40), solved
//! through its Kronecker form (A^T (x) I + I (x) A^T) vec(P) = -vec(Q). Used once when a
//! controller is built, never in a step.

use nalgebra::DMatrix;

/// Solve P A + A^T P = -Q for symmetric P. `None` when the equation is singular (A has
/// eigenvalues lambda_i + lambda_j = 0) or the sizes disagree.
pub fn solve_lyapunov(a: &DMatrix<f64>, q: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    let n = a.nrows();
    if a.ncols() != n || q.nrows() != n || q.ncols() != n {
        return None;
    }
    let at = a.transpose();
    let eye = DMatrix::<f64>::identity(n, n);
    // vec(P A) = (A^T (x) I) vec(P), vec(A^T P) = (I (x) A^T) vec(P), column-major vec.
    let k = at.kronecker(&eye) + eye.kronecker(&at);
    let rhs = DMatrix::from_column_slice(n * n, 1, (-q).as_slice());
    let x = k.lu().solve(&rhs)?;
    let p = DMatrix::from_column_slice(n, n, x.as_slice());
    Some((&p + p.transpose()) * 0.5)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn solves_a_stable_system_and_the_residual_vanishes() {
        // Ax of eq 40 for one axis: [0 1; -b -a].
        let (a_m, b_m) = (200.0, 21933.0);
        let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, -b_m, -a_m]);
        let q = DMatrix::from_row_slice(2, 2, &[3.0, 0.0, 0.0, 0.5]);
        let p = solve_lyapunov(&a, &q).unwrap();
        let residual = &p * &a + a.transpose() * &p + &q;
        assert!(residual.norm() < 1e-9 * q.norm());
        // Closed form for this 2x2 case: p12 = q1 / (2b), p22 = (p12 + q2/2) / a.
        let p12 = 3.0 / (2.0 * b_m);
        assert!((p[(0, 1)] - p12).abs() < 1e-15);
        assert!((p[(1, 1)] - (p12 + 0.25) / a_m).abs() < 1e-15);
        assert!(p.symmetric_eigen().eigenvalues.min() > 0.0);
    }

    #[test]
    fn refuses_a_singular_equation() {
        // A with eigenvalues +1 and -1: lambda_1 + lambda_2 = 0.
        let a = DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 0.0, -1.0]);
        assert!(solve_lyapunov(&a, &DMatrix::identity(2, 2)).is_none());
    }
}
