//! Timing histogram: percentiles within the bucket resolution of the exact
//! values, counters and summaries.

use hcm_gateway::rt::Histogram;
use rand::{Rng, SeedableRng};

fn exact_quantile(sorted: &[u64], q: f64) -> u64 {
    let rank = ((q * sorted.len() as f64).ceil() as usize).max(1);
    sorted[rank - 1]
}

#[test]
fn percentiles_match_exact_values_within_resolution() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    for case in 0..4 {
        let mut h = Histogram::new();
        let mut values: Vec<u64> = (0..20_000)
            .map(|_| match case {
                0 => rng.random_range(0..64),
                1 => rng.random_range(10_000..60_000),
                // Heavy tail: mostly ~50 µs, a few ms-long outliers.
                2 => {
                    if rng.random_bool(0.002) {
                        rng.random_range(1_000_000..5_000_000)
                    } else {
                        rng.random_range(40_000..60_000)
                    }
                }
                _ => 1u64 << rng.random_range(0..40),
            })
            .collect();
        for &v in &values {
            h.record(v);
        }
        values.sort_unstable();
        for q in [0.5, 0.99, 0.999, 1.0] {
            let want = exact_quantile(&values, q);
            let got = h.quantile(q);
            assert!(got >= want, "case {case} q {q}: {got} < exact {want}");
            let tolerance = want / 32;
            assert!(
                got - want <= tolerance,
                "case {case} q {q}: {got} vs exact {want}"
            );
        }
        let s = h.summary();
        assert_eq!(s.count, values.len() as u64);
        assert_eq!(s.max_ns, *values.last().unwrap());
        assert_eq!(s.min_ns, values[0]);
        let mean = values.iter().map(|&v| v as u128).sum::<u128>() / values.len() as u128;
        assert_eq!(s.mean_ns, mean as u64);
    }
}

#[test]
fn empty_and_clear() {
    let mut h = Histogram::new();
    assert_eq!(h.summary(), Default::default());
    h.record(123);
    assert_eq!(h.quantile(0.5), 123);
    h.clear();
    assert_eq!(h.count(), 0);
    h.record(u64::MAX);
    assert_eq!(h.max(), u64::MAX);
    assert_eq!(h.quantile(0.5), u64::MAX);
}
