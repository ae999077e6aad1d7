//! Min/max decimation for drawing: a long run becomes at most two points per pixel column
//! (the column's minimum and maximum, in time order), so peaks survive and a 10-minute 1 kHz run
//! draws in milliseconds. Non-finite samples are skipped.

/// A point `(t, y)`.
type Point = (f64, f64);

/// Points `(t, y)` of the finite samples of `y` over `t0..=t1`, reduced to the minimum and the
/// maximum of each of `columns` equal time slices when there are more than `2·columns`.
pub(crate) fn min_max(t: &[f64], y: &[f64], t0: f64, t1: f64, columns: usize) -> Vec<(f64, f64)> {
    let finite = t
        .iter()
        .zip(y)
        .filter(|(t, y)| t.is_finite() && y.is_finite())
        .map(|(t, y)| (*t, *y));
    let n = finite.clone().count();
    let columns = columns.max(1);
    if n <= 2 * columns || t1 <= t0 {
        return finite.collect();
    }
    let scale = columns as f64 / (t1 - t0);
    let column = |t: f64| (((t - t0) * scale).floor().max(0.0) as usize).min(columns - 1);
    let mut out = Vec::with_capacity(2 * columns + 2);
    // (column, lowest point, highest point) of the column being filled
    let mut current: Option<(usize, Point, Point)> = None;
    let flush = |out: &mut Vec<(f64, f64)>, lo: (f64, f64), hi: (f64, f64)| {
        let (a, b) = if lo.0 <= hi.0 { (lo, hi) } else { (hi, lo) };
        out.push(a);
        if b != a {
            out.push(b);
        }
    };
    for p in finite {
        let c = column(p.0);
        match &mut current {
            Some((col, lo, hi)) if *col == c => {
                if p.1 < lo.1 {
                    *lo = p;
                }
                if p.1 > hi.1 {
                    *hi = p;
                }
            }
            _ => {
                if let Some((_, lo, hi)) = current {
                    flush(&mut out, lo, hi);
                }
                current = Some((c, p, p));
            }
        }
    }
    if let Some((_, lo, hi)) = current {
        flush(&mut out, lo, hi);
    }
    out
}

/// Smallest and largest finite value of `v`, if any.
pub(crate) fn finite_range(v: impl IntoIterator<Item = f64>) -> Option<(f64, f64)> {
    v.into_iter()
        .filter(|x| x.is_finite())
        .fold(None, |acc, x| match acc {
            None => Some((x, x)),
            Some((lo, hi)) => Some((lo.min(x), hi.max(x))),
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keeps_peaks_and_bounds_the_point_count() {
        let n = 600_000; // 10 min at 1 kHz
        let t: Vec<f64> = (0..n).map(|k| k as f64 * 1e-3).collect();
        let mut y: Vec<f64> = t.iter().map(|t| (t * 0.5).sin()).collect();
        y[123_457] = 9.0; // a one-sample spike
        y[400_001] = -7.0;
        let pts = min_max(&t, &y, 0.0, t[n - 1], 1500);
        assert!(pts.len() <= 3000, "{} points", pts.len());
        assert!(pts.iter().any(|p| p.1 == 9.0));
        assert!(pts.iter().any(|p| p.1 == -7.0));
        assert!(pts.windows(2).all(|w| w[0].0 <= w[1].0), "time order kept");
    }

    #[test]
    fn skips_nan_and_keeps_short_series() {
        let t = [0.0, 1.0, 2.0, 3.0];
        let y = [1.0, f64::NAN, 3.0, f64::INFINITY];
        assert_eq!(min_max(&t, &y, 0.0, 3.0, 100), vec![(0.0, 1.0), (2.0, 3.0)]);
        assert!(min_max(&t, &[f64::NAN; 4], 0.0, 3.0, 100).is_empty());
        assert_eq!(finite_range([f64::NAN, 2.0, -1.0]), Some((-1.0, 2.0)));
        assert_eq!(finite_range([f64::NAN]), None);
    }
}
