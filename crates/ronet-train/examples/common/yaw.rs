//! What the yaw examples share: yaw in degrees and the least-squares line of predicted on true.

use ronet_data::geometry::{self, Pose};

pub fn yaw_deg(pose: &Pose) -> f64 {
    geometry::yaw(pose).to_degrees()
}

/// `(slope, intercept)` of the least-squares line of `predicted` on `truth`, with an intercept so a
/// constant bias does not distort the slope (slope 0 when the truth does not vary).
pub fn line_fit(truth: &[f64], predicted: &[f64]) -> (f64, f64) {
    let n = truth.len().max(1) as f64;
    let mean_true = truth.iter().sum::<f64>() / n;
    let mean_predicted = predicted.iter().sum::<f64>() / n;
    let var: f64 = truth.iter().map(|t| (t - mean_true).powi(2)).sum();
    let cov: f64 = truth
        .iter()
        .zip(predicted)
        .map(|(t, p)| (t - mean_true) * (p - mean_predicted))
        .sum();
    let slope = if var > 0.0 { cov / var } else { 0.0 };
    (slope, mean_predicted - slope * mean_true)
}
