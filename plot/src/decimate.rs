//! Thinning long recordings for drawing without hiding what matters.

/// Thins `(x, y)` to at most `2 × buckets` points: for each run of consecutive samples the
/// minimum and the maximum, in their original order. Unlike taking every n-th sample this
/// keeps every spike visible, which is what an engineer scans a tracking-error plot for.
/// A run that holds a non-finite sample (a missed sample recorded as NaN) also yields one
/// NaN point after its extremes, so the chart shows the gap instead of bridging it.
/// Inputs shorter than `2 × buckets` come back unchanged.
pub fn decimate_min_max(x: &[f64], y: &[f64], buckets: usize) -> (Vec<f64>, Vec<f64>) {
    let n = x.len().min(y.len());
    if buckets == 0 || n <= 2 * buckets {
        return (x[..n].to_vec(), y[..n].to_vec());
    }
    let mut xs = Vec::with_capacity(2 * buckets);
    let mut ys = Vec::with_capacity(2 * buckets);
    for b in 0..buckets {
        let lo = b * n / buckets;
        let hi = (b + 1) * n / buckets;
        let mut min: Option<usize> = None;
        let mut max: Option<usize> = None;
        let mut gap = None;
        for i in lo..hi {
            if !y[i].is_finite() || !x[i].is_finite() {
                gap = gap.or(Some(i));
                continue;
            }
            if min.is_none_or(|m| y[i] < y[m]) {
                min = Some(i);
            }
            if max.is_none_or(|m| y[i] > y[m]) {
                max = Some(i);
            }
        }
        if let (Some(a), Some(b)) = (min, max) {
            let (first, second) = if a <= b { (a, b) } else { (b, a) };
            xs.push(x[first]);
            ys.push(y[first]);
            if second != first {
                xs.push(x[second]);
                ys.push(y[second]);
            }
        }
        if let Some(g) = gap {
            xs.push(x[g]);
            ys.push(f64::NAN);
        }
    }
    (xs, ys)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keeps_a_single_spike_and_the_envelope() {
        let n = 100_000;
        let x: Vec<f64> = (0..n).map(|i| i as f64).collect();
        let mut y: Vec<f64> = x.iter().map(|v| (v * 1e-3).sin()).collect();
        y[54_321] = 10.0;
        let (xs, ys) = decimate_min_max(&x, &y, 500);
        assert!(xs.len() <= 1000);
        assert!(xs.windows(2).all(|w| w[0] < w[1]), "order kept");
        let top = ys.iter().cloned().fold(f64::MIN, f64::max);
        assert_eq!(top, 10.0);
        assert!(xs.contains(&54_321.0));
        let bottom = ys.iter().cloned().fold(f64::MAX, f64::min);
        assert!(bottom < -0.999);
    }

    #[test]
    fn a_missed_sample_stays_a_gap() {
        let x: Vec<f64> = (0..1000).map(|i| i as f64).collect();
        let mut y = vec![1.0; 1000];
        y[500] = f64::NAN;
        let (_, ys) = decimate_min_max(&x, &y, 10);
        assert_eq!(ys.iter().filter(|v| v.is_nan()).count(), 1);
        assert_eq!(ys.iter().filter(|v| v.is_finite()).count(), 10);
    }

    #[test]
    fn short_input_is_unchanged() {
        let (xs, ys) = decimate_min_max(&[1.0, 2.0], &[3.0, 4.0], 10);
        assert_eq!((xs, ys), (vec![1.0, 2.0], vec![3.0, 4.0]));
    }
}
