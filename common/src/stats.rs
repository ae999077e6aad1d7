//! One percentile definition for every figure of the workspace: the benches (`polyknee bench`),
//! the fault figures and `polyknee top` all call [`percentile`], so their p50/p99 agree.

/// Nearest-rank percentile `q` (0..=1) of `sorted` (ascending): the smallest sample with at
/// least a fraction `q` of the samples at or below it. `q` = 0 gives the minimum, 1 the
/// maximum; `q` outside 0..=1 is clamped (NaN reads as 0). `None` when `sorted` is empty.
///
/// The rank is `ceil(q · n)`, computed so that a product that lands a rounding error above a
/// whole number (0.07 · 100 = 7.000000000000001) keeps that whole number.
pub fn percentile<T: Copy>(sorted: &[T], q: f64) -> Option<T> {
    let n = sorted.len();
    if n == 0 {
        return None;
    }
    let q = if q.is_nan() { 0.0 } else { q.clamp(0.0, 1.0) };
    let x = q * n as f64;
    let rank = (x - x * 1e-12).ceil() as usize;
    sorted.get(rank.clamp(1, n) - 1).copied()
}

/// [`percentile`] of `v` after sorting it in place (total order; NaN samples sort last); NaN
/// when `v` is empty.
pub fn percentile_f64(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    percentile(v, q).unwrap_or(f64::NAN)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_rank_of_small_sets() {
        assert_eq!(percentile::<u64>(&[], 0.5), None);
        assert_eq!(percentile(&[7], 0.99), Some(7));
        assert_eq!(percentile(&[7], 0.0), Some(7));
        let four = [1, 2, 3, 4];
        assert_eq!(percentile(&four, 0.0), Some(1));
        assert_eq!(percentile(&four, 0.25), Some(1));
        assert_eq!(percentile(&four, 0.26), Some(2));
        assert_eq!(percentile(&four, 0.5), Some(2));
        assert_eq!(percentile(&four, 0.51), Some(3));
        assert_eq!(percentile(&four, 0.99), Some(4));
        assert_eq!(percentile(&four, 1.0), Some(4));
        assert_eq!(percentile(&four, 7.0), Some(4), "clamped");
        assert_eq!(percentile(&four, -1.0), Some(1), "clamped");
        assert_eq!(percentile(&four, f64::NAN), Some(1));
    }

    #[test]
    fn nearest_rank_of_1_to_1000() {
        let v: Vec<u32> = (1..=1000).collect();
        let at = |q| percentile(&v, q);
        assert_eq!(at(0.5), Some(500));
        assert_eq!(at(0.99), Some(990));
        assert_eq!(at(0.999), Some(999));
        assert_eq!(at(0.9991), Some(1000));
        // q · n a rounding error above a whole number keeps it
        let h: Vec<u32> = (1..=100).collect();
        assert_eq!(percentile(&h, 0.07), Some(7));
        assert_eq!(percentile(&h, 0.29), Some(29));
        assert_eq!(percentile(&h, 0.57), Some(57));
    }

    #[test]
    fn even_count_median_is_the_lower_middle() {
        // the definition the benches used to disagree on: 20 runs, p50 is the 10th
        let v: Vec<f64> = (1..=20).map(f64::from).collect();
        assert_eq!(percentile(&v, 0.5), Some(10.0));
        let mut w: Vec<f64> = v.iter().rev().copied().collect();
        assert_eq!(percentile_f64(&mut w, 0.5), 10.0);
        assert_eq!(percentile_f64(&mut w, 1.0), 20.0);
        assert!(percentile_f64(&mut [], 0.5).is_nan());
        let mut with_nan = vec![3.0, f64::NAN, 1.0, 2.0];
        assert_eq!(percentile_f64(&mut with_nan, 0.75), 3.0, "NaN sorts last");
    }
}
