//! Small dense linear algebra on caller-owned slices (no allocation), for the dof x dof systems of
//! the quasi-Newton solver whose size is only known at run time.

/// In-place Cholesky factorisation of the symmetric positive definite `n x n` matrix `a`
/// (row-major; only the lower triangle is read and written). Returns false if `a` is not
/// (numerically) positive definite.
pub(crate) fn cholesky_in_place(a: &mut [f64], n: usize) -> bool {
    if a.len() < n * n {
        return false;
    }
    for j in 0..n {
        let mut d = a[j * n + j];
        for k in 0..j {
            d -= a[j * n + k] * a[j * n + k];
        }
        // Also refuses NaN.
        if d.is_nan() || d <= 1e-300 {
            return false;
        }
        let d = d.sqrt();
        a[j * n + j] = d;
        for i in j + 1..n {
            let mut s = a[i * n + j];
            for k in 0..j {
                s -= a[i * n + k] * a[j * n + k];
            }
            a[i * n + j] = s / d;
        }
    }
    true
}

/// Solves `L L^T x = b` in place, with `l` from [`cholesky_in_place`].
pub(crate) fn cholesky_solve_in_place(l: &[f64], n: usize, b: &mut [f64]) {
    for i in 0..n {
        let mut s = b[i];
        for k in 0..i {
            s -= l[i * n + k] * b[k];
        }
        b[i] = s / l[i * n + i];
    }
    for i in (0..n).rev() {
        let mut s = b[i];
        for k in i + 1..n {
            s -= l[k * n + i] * b[k];
        }
        b[i] = s / l[i * n + i];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn solves_spd_system() {
        // A = M M^T + I for a fixed M.
        let m = [1.0, 2.0, 0.5, -1.0, 0.3, 0.7, 0.2, -0.4, 1.5];
        let n = 3;
        let mut a = [0.0; 9];
        for i in 0..n {
            for j in 0..n {
                a[i * n + j] = (0..n).map(|k| m[i * n + k] * m[j * n + k]).sum::<f64>()
                    + if i == j { 1.0 } else { 0.0 };
            }
        }
        let x = [0.3, -1.2, 2.0];
        let mut b: Vec<f64> = (0..n)
            .map(|i| (0..n).map(|j| a[i * n + j] * x[j]).sum())
            .collect();
        let mut l = a;
        assert!(cholesky_in_place(&mut l, n));
        cholesky_solve_in_place(&l, n, &mut b);
        for i in 0..n {
            assert!((b[i] - x[i]).abs() < 1e-12);
        }
        let mut not_pd = [1.0, 2.0, 2.0, 1.0];
        assert!(!cholesky_in_place(&mut not_pd, 2));
    }
}
