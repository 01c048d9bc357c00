//! Every conversion between the Tello's wire units and SI, in one place.
//!
//! Unit assumptions (the spec notes that the sources conflict):
//! - `vgx`, `vgy`, `vgz`: decimetres per second (the SDK 3.0 guide). The 1.3/2.0 guides give no
//!   unit; tello-asyncio reads cm/s and tello_ros m/s.
//! - `agx`, `agy`, `agz`: thousandths of g (the 1.3 `acceleration?` text). At rest `agz` reads
//!   about -1000, which fits 1 g = 1000 mg. The 3.0 guide's cm/s^2 would also fit; we pick mg.
//! - `baro`: metres with an arbitrary zero (captures range from -142 to 150).
//! - `h`, `tof`, pad `x y z`: centimetres. `height?` replies in decimetres, `tof?` in millimetres.

/// Standard gravity, m/s^2.
pub const G_M_S2: f64 = 9.80665;

/// Decimetres per second (`vgx`, `vgy`, `vgz`) to m/s.
pub fn dm_s_to_m_s(v: f64) -> f64 {
    v / 10.0
}
/// m/s to decimetres per second, as state strings carry velocity.
pub fn m_s_to_dm_s(v: f64) -> f64 {
    v * 10.0
}
/// Centimetres (`h`, `tof`, pad `x y z`, command distances) to metres.
pub fn cm_to_m(v: f64) -> f64 {
    v / 100.0
}
/// Metres to centimetres.
pub fn m_to_cm(v: f64) -> f64 {
    v * 100.0
}
/// Decimetres (`height?` replies) to metres.
pub fn dm_to_m(v: f64) -> f64 {
    v / 10.0
}
/// Millimetres (`tof?` replies) to metres.
pub fn mm_to_m(v: f64) -> f64 {
    v / 1000.0
}
/// Thousandths of g (`agx`, `agy`, `agz`) to m/s^2, with g = [`G_M_S2`].
pub fn milli_g_to_m_s2(v: f64) -> f64 {
    v * G_M_S2 / 1000.0
}
/// m/s^2 to thousandths of g, as state strings carry acceleration.
pub fn m_s2_to_milli_g(v: f64) -> f64 {
    v * 1000.0 / G_M_S2
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips_are_exact_after_rounding() {
        for raw in -1200..1200 {
            let v = raw as f64;
            assert_eq!(m_s2_to_milli_g(milli_g_to_m_s2(v)).round(), v);
            assert_eq!(m_s_to_dm_s(dm_s_to_m_s(v)).round(), v);
            assert_eq!(m_to_cm(cm_to_m(v)).round(), v);
        }
        assert!((milli_g_to_m_s2(-1000.0) + G_M_S2).abs() < 1e-12);
    }
}
