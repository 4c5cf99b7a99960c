//! Decimation for plots: a 12 M-point trace drawn into 1000 pixel columns keeps, per
//! column, the minimum and the maximum, so a one-cycle spike is still visible (plain
//! subsampling would drop it).

/// Reduces `(x, y)` (x increasing) to at most `2 * columns` points: per column of equal
/// index span, its minimum and maximum in time order. NaNs (missed samples) are skipped.
/// Short inputs come back unchanged.
pub fn min_max(x: &[f64], y: &[f64], columns: usize) -> (Vec<f64>, Vec<f64>) {
    let n = x.len().min(y.len());
    if columns == 0 || n <= 2 * columns {
        return (x[..n].to_vec(), y[..n].to_vec());
    }
    let mut ox = Vec::with_capacity(2 * columns);
    let mut oy = Vec::with_capacity(2 * columns);
    for c in 0..columns {
        let (a, b) = (c * n / columns, (c + 1) * n / columns);
        let mut lo: Option<usize> = None;
        let mut hi: Option<usize> = None;
        for i in a..b {
            if y[i].is_nan() {
                continue;
            }
            if lo.is_none_or(|j| y[i] < y[j]) {
                lo = Some(i);
            }
            if hi.is_none_or(|j| y[i] > y[j]) {
                hi = Some(i);
            }
        }
        let (Some(lo), Some(hi)) = (lo, hi) else {
            continue;
        };
        let (first, second) = if lo <= hi { (lo, hi) } else { (hi, lo) };
        ox.push(x[first]);
        oy.push(y[first]);
        if second != first {
            ox.push(x[second]);
            oy.push(y[second]);
        }
    }
    (ox, oy)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_single_spike_survives() {
        let n = 1_000_000;
        let x: Vec<f64> = (0..n).map(|i| i as f64).collect();
        let mut y = vec![0.0; n];
        y[123_457] = 9.0;
        y[800_001] = -4.0;
        let (dx, dy) = min_max(&x, &y, 500);
        assert!(dx.len() <= 1000);
        assert!(dy.contains(&9.0) && dy.contains(&-4.0));
        assert!(dx.windows(2).all(|w| w[0] <= w[1]), "time order kept");
    }

    #[test]
    fn short_series_are_unchanged_and_nan_skipped() {
        let (x, y) = min_max(&[0.0, 1.0], &[1.0, 2.0], 10);
        assert_eq!((x, y), (vec![0.0, 1.0], vec![1.0, 2.0]));
        let x: Vec<f64> = (0..100).map(f64::from).collect();
        let mut y = vec![1.0; 100];
        y[5] = f64::NAN;
        let (_, dy) = min_max(&x, &y, 10);
        assert!(dy.iter().all(|v| !v.is_nan()));
    }
}
