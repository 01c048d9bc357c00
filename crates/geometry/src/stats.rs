//! Order statistics, computed one way everywhere: the nearest-rank percentile of a sample (the
//! value at index `round((n - 1) p)` of the sorted sample), whose p = 0.5 is the upper median.

/// The `p` percentile (0 to 1) of `values`, sorted in place; `None` when empty.
pub fn percentile(values: &mut [f64], p: f64) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    values.sort_by(f64::total_cmp);
    let at = ((values.len() - 1) as f64 * p.clamp(0.0, 1.0)).round() as usize;
    Some(values[at])
}

/// The upper median of `values` (the middle element once sorted), sorted in place; `None`
/// when empty.
pub fn median(values: &mut [f64]) -> Option<f64> {
    percentile(values, 0.5)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_rank_and_the_upper_median() {
        let mut v = vec![4.0, 1.0, 3.0, 2.0];
        assert_eq!(median(&mut v), Some(3.0));
        assert_eq!(percentile(&mut v, 0.0), Some(1.0));
        assert_eq!(percentile(&mut v, 1.0), Some(4.0));
        assert_eq!(percentile(&mut [5.0, 1.0, 3.0], 0.5), Some(3.0));
        assert_eq!(percentile(&mut [], 0.5), None);
        let mut hundred: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(percentile(&mut hundred, 0.99), Some(99.0));
    }
}
