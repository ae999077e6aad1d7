//! The septic smoothstep: a C³ ramp from 0 to 1 with zero 1st–3rd derivatives at both ends.

/// S(τ) = 35τ⁴ − 84τ⁵ + 70τ⁶ − 20τ⁷ and its derivatives with respect to τ,
/// `[S, S', S'', S''']`; 0 before τ = 0 and 1 after τ = 1 (NaN gives `[0, 0, 0, 0]`).
/// S' = 140u³, S'' = 420u²(1 − 2τ), S''' = 840u((1 − 2τ)² − u) with u = τ(1 − τ).
pub(super) fn septic(tau: f64) -> [f64; 4] {
    if tau >= 1.0 {
        return [1.0, 0.0, 0.0, 0.0];
    }
    if tau.is_nan() || tau <= 0.0 {
        return [0.0; 4];
    }
    let u = tau * (1.0 - tau);
    let v = 1.0 - 2.0 * tau;
    let s = tau.powi(4) * (35.0 + tau * (-84.0 + tau * (70.0 - 20.0 * tau)));
    [
        s,
        140.0 * u.powi(3),
        420.0 * u * u * v,
        840.0 * u * (v * v - u),
    ]
}

/// The septic smoothstep stretched over `duration_s` from `start_s`: w(t) = S((t − t0)/T) and
/// its time derivatives `[w, w' (1/s), w'' (1/s²), w''' (1/s³)]`.
pub(super) fn ramp(t_s: f64, start_s: f64, duration_s: f64) -> [f64; 4] {
    let [s, s1, s2, s3] = septic((t_s - start_s) / duration_s);
    let inv = 1.0 / duration_s;
    [s, s1 * inv, s2 * inv * inv, s3 * inv * inv * inv]
}
