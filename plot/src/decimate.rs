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

/// The min and max of `y` in each of `columns` equal spans of `x` (sorted): the centre
/// of each span, its lowest and its highest finite value. A span with no finite sample
/// (an overrun gap, a stretch of missed samples) is NaN in both, a gap in the envelope.
pub fn envelope(x: &[f64], y: &[f64], columns: usize) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let n = x.len().min(y.len());
    let (Some(&first), Some(&last)) = (x[..n].first(), x[..n].last()) else {
        return Default::default();
    };
    let columns = columns.max(1);
    let width = (last - first) / columns as f64;
    if width.is_nan() || width <= 0.0 {
        return (x[..n].to_vec(), y[..n].to_vec(), y[..n].to_vec());
    }
    let mut lo = vec![f64::NAN; columns];
    let mut hi = vec![f64::NAN; columns];
    for i in 0..n {
        if !y[i].is_finite() {
            continue;
        }
        let c = (((x[i] - first) / width) as usize).min(columns - 1);
        // f64::min/max ignore the NaN a column starts with.
        lo[c] = lo[c].min(y[i]);
        hi[c] = hi[c].max(y[i]);
    }
    let xs = (0..columns)
        .map(|c| first + (c as f64 + 0.5) * width)
        .collect();
    (xs, lo, hi)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_envelope_spans_each_column_and_leaves_empty_columns_as_gaps() {
        let mut x: Vec<f64> = (0..1000).map(|i| i as f64 * 1e-3).collect();
        let y: Vec<f64> = x.iter().map(|t| (t * 400.0).sin()).collect();
        // An overrun: no samples between 0.5 and 0.6 s.
        x.iter_mut().filter(|t| **t >= 0.5).for_each(|t| *t += 0.1);
        let (xs, lo, hi) = envelope(&x, &y, 11);
        assert_eq!((xs.len(), lo.len(), hi.len()), (11, 11, 11));
        let gaps = lo.iter().filter(|v| v.is_nan()).count();
        assert_eq!(gaps, 1, "{lo:?}");
        for (l, h) in lo.iter().zip(&hi).filter(|(l, _)| l.is_finite()) {
            assert!(*l < -0.99 && *h > 0.99, "{l} {h}");
        }
    }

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
