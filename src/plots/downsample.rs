//! Min/max-preserving downsampling for drawing: a 22 000-cycle run becomes
//! a few thousand points with every bucket's extremes kept, so chattering
//! stays visible at its true amplitude. Works on a copy; the data are not
//! changed.

/// Points of one unbroken line.
pub type Segment = Vec<(f64, f64)>;

/// Reduces `(time[k], values[k])` to at most about `2 · buckets` points: the
/// samples are cut into `buckets` runs of consecutive indices and each run
/// keeps its minimum and its maximum, in time order, plus the first and last
/// sample. A non-finite time or value breaks the line, so the result is one
/// [`Segment`] per stretch of finite samples. Short inputs are returned whole.
pub fn min_max(time: &[f64], values: &[f64], buckets: usize) -> Vec<Segment> {
    let n = time.len().min(values.len());
    let bucket = if buckets == 0 || n <= 2 * buckets {
        1
    } else {
        n.div_ceil(buckets)
    };
    let finite = |k: usize| time[k].is_finite() && values[k].is_finite();

    let mut segments = Vec::new();
    let mut k = 0;
    while k < n {
        if !finite(k) {
            k += 1;
            continue;
        }
        let start = k;
        while k < n && finite(k) {
            k += 1;
        }
        segments.push(reduce(&time[start..k], &values[start..k], bucket));
    }
    segments
}

/// One finite stretch, `bucket` samples per bucket.
fn reduce(time: &[f64], values: &[f64], bucket: usize) -> Segment {
    if bucket <= 1 {
        return time.iter().copied().zip(values.iter().copied()).collect();
    }
    let mut out = Vec::with_capacity(2 * time.len() / bucket + 4);
    out.push((time[0], values[0]));
    let mut first = 0;
    while first < time.len() {
        let last = (first + bucket).min(time.len());
        let (mut lo, mut hi) = (first, first);
        for k in first..last {
            if values[k] < values[lo] {
                lo = k;
            }
            if values[k] > values[hi] {
                hi = k;
            }
        }
        let (a, b) = if lo <= hi { (lo, hi) } else { (hi, lo) };
        for k in [a, b] {
            if out.last() != Some(&(time[k], values[k])) {
                out.push((time[k], values[k]));
            }
        }
        first = last;
    }
    let end = time.len() - 1;
    if out.last() != Some(&(time[end], values[end])) {
        out.push((time[end], values[end]));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keeps_every_buckets_extremes() {
        let n = 22_000;
        let time: Vec<f64> = (0..n).map(|k| k as f64 * 1e-3).collect();
        // A slow sine with a ±1 chattering spike every 7th sample.
        let values: Vec<f64> = (0..n)
            .map(|k| (k as f64 * 1e-3).sin() + if k % 7 == 0 { 1.0 } else { 0.0 })
            .collect();
        let segments = min_max(&time, &values, 1000);
        assert_eq!(segments.len(), 1);
        let points = &segments[0];
        assert!(points.len() <= 2 * 1000 + 2, "{} points", points.len());
        assert!(points.len() >= 1000);
        let max = values.iter().cloned().fold(f64::MIN, f64::max);
        let min = values.iter().cloned().fold(f64::MAX, f64::min);
        let kept_max = points.iter().map(|p| p.1).fold(f64::MIN, f64::max);
        let kept_min = points.iter().map(|p| p.1).fold(f64::MAX, f64::min);
        assert_eq!((kept_min, kept_max), (min, max));
        assert!(points.windows(2).all(|w| w[0].0 < w[1].0), "time order");
        assert_eq!(points.first().unwrap().0, 0.0);
        assert_eq!(points.last().unwrap().0, time[n - 1]);
    }

    #[test]
    fn short_input_is_returned_whole_and_gaps_split_lines() {
        let time = [0.0, 1.0, 2.0, 3.0, 4.0];
        let values = [1.0, 2.0, f64::NAN, 4.0, 5.0];
        let segments = min_max(&time, &values, 100);
        assert_eq!(
            segments,
            vec![vec![(0.0, 1.0), (1.0, 2.0)], vec![(3.0, 4.0), (4.0, 5.0)]]
        );
        assert!(min_max(&[], &[], 10).is_empty());
    }
}
