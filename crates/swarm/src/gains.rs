//! One edit of the controller's settings, validated the same way whichever front end made it.

use crate::SwarmError;
use control::ControllerConfig;
use serde::Deserialize;

/// The fields to change; `None` keeps the current value. JSON (the dashboard's
/// `POST /api/gains`) uses these names; the command language uses `KEY=VALUE` words
/// ([`GainEdit::from_words`]).
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GainEdit {
    /// Proportional gains for x, y, z, yaw (1/s).
    pub kp: Option<[f64; 4]>,
    /// Derivative gains for x, y, z, yaw (dimensionless).
    pub kd: Option<[f64; 4]>,
    /// Derivative filter's weight of its previous value.
    pub alpha: Option<f64>,
    /// Derivative filter's weight of the new raw derivative.
    pub beta: Option<f64>,
    /// Limit on horizontal speed, m/s.
    pub max_speed_m_s: Option<f64>,
    /// Limit on vertical speed, m/s.
    pub max_vertical_m_s: Option<f64>,
    /// Limit on yaw rate, deg/s.
    pub max_yaw_rate_deg_s: Option<f64>,
    /// Control loop rate, Hz.
    pub rate_hz: Option<f64>,
    /// Gain on the reference's feedforward: 0 is plain PD, 1 removes its lag behind a moving
    /// reference.
    pub velocity_feedforward: Option<f64>,
}

const AXES: [&str; 4] = ["x", "y", "z", "yaw"];

impl GainEdit {
    /// `kp_x=0.6 kd_yaw=0.1 alpha=0.7 beta=0.3 max_speed=0.5 max_vertical=0.4 max_yaw_rate=60
    /// rate=30 feedforward=1`; a per-axis gain keeps the other axes of `current`.
    pub fn from_words(words: &[&str], current: &ControllerConfig) -> Result<GainEdit, SwarmError> {
        let mut e = GainEdit::default();
        for kv in words {
            let (k, v) = kv
                .split_once('=')
                .ok_or_else(|| SwarmError::Gains(format!("{kv:?} is not KEY=VALUE")))?;
            let v: f64 = v
                .parse()
                .map_err(|err| SwarmError::Gains(format!("{k}: {err}")))?;
            let slot = match k {
                "alpha" => &mut e.alpha,
                "beta" => &mut e.beta,
                "max_speed" => &mut e.max_speed_m_s,
                "max_vertical" => &mut e.max_vertical_m_s,
                "max_yaw_rate" => &mut e.max_yaw_rate_deg_s,
                "rate" => &mut e.rate_hz,
                "feedforward" => &mut e.velocity_feedforward,
                _ => {
                    let per_axis = k
                        .split_once('_')
                        .map(|(g, a)| (g, AXES.iter().position(|x| *x == a)));
                    let (gains, now, i) = match per_axis {
                        Some(("kp", Some(i))) => (&mut e.kp, current.gains.kp, i),
                        Some(("kd", Some(i))) => (&mut e.kd, current.gains.kd, i),
                        _ => return Err(SwarmError::Gains(format!("unknown key {k:?}"))),
                    };
                    gains.get_or_insert(now)[i] = v;
                    continue;
                }
            };
            *slot = Some(v);
        }
        Ok(e)
    }

    /// `current` with the edit applied. Every value must be finite; limits and rate positive.
    pub fn apply(&self, current: &ControllerConfig) -> Result<ControllerConfig, SwarmError> {
        let finite = [
            self.kp.unwrap_or_default().to_vec(),
            self.kd.unwrap_or_default().to_vec(),
            [self.alpha, self.beta, self.velocity_feedforward]
                .iter()
                .flatten()
                .copied()
                .collect(),
        ]
        .concat()
        .iter()
        .all(|x| x.is_finite());
        let positive = |v: Option<f64>| v.is_none_or(|x| x > 0.0 && x.is_finite());
        if !finite
            || !positive(self.max_speed_m_s)
            || !positive(self.max_vertical_m_s)
            || !positive(self.max_yaw_rate_deg_s)
            || !positive(self.rate_hz)
        {
            return Err(SwarmError::Gains(
                "every value must be finite; limits and rate positive".into(),
            ));
        }
        let mut c = current.clone();
        if let Some(v) = self.kp {
            c.gains.kp = v;
        }
        if let Some(v) = self.kd {
            c.gains.kd = v;
        }
        c.alpha = self.alpha.unwrap_or(c.alpha);
        c.beta = self.beta.unwrap_or(c.beta);
        c.max_speed_m_s = self.max_speed_m_s.unwrap_or(c.max_speed_m_s);
        c.max_vertical_m_s = self.max_vertical_m_s.unwrap_or(c.max_vertical_m_s);
        c.max_yaw_rate_deg_s = self.max_yaw_rate_deg_s.unwrap_or(c.max_yaw_rate_deg_s);
        c.rate_hz = self.rate_hz.unwrap_or(c.rate_hz);
        c.velocity_feedforward = self.velocity_feedforward.unwrap_or(c.velocity_feedforward);
        Ok(c)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn words_and_json_make_the_same_edit() {
        let now = ControllerConfig::default();
        let words = GainEdit::from_words(&["kp_y=1.5", "kd_yaw=0.3", "rate=20"], &now).unwrap();
        let mut kp = now.gains.kp;
        kp[1] = 1.5;
        let mut kd = now.gains.kd;
        kd[3] = 0.3;
        let json: GainEdit = serde_json::from_value(serde_json::json!({
            "kp": kp, "kd": kd, "rate_hz": 20.0
        }))
        .unwrap();
        assert_eq!(words, json);
        let c = words.apply(&now).unwrap();
        assert_eq!(c.gains.kp, kp);
        assert_eq!(c.gains.kd, kd);
        assert_eq!(c.rate_hz, 20.0);
        assert_eq!(c.alpha, now.alpha, "untouched fields stay");
    }

    #[test]
    fn bad_edits_are_refused_with_a_reason() {
        let now = ControllerConfig::default();
        for (words, why) in [
            (&["kp_w=1"][..], "unknown key"),
            (&["kp_x"][..], "not KEY=VALUE"),
            (&["alpha=fast"][..], "alpha"),
        ] {
            let e = GainEdit::from_words(words, &now).unwrap_err().to_string();
            assert!(e.contains(why), "{words:?}: {e}");
        }
        for bad in [
            GainEdit {
                rate_hz: Some(0.0),
                ..Default::default()
            },
            GainEdit {
                kp: Some([f64::NAN, 0.0, 0.0, 0.0]),
                ..Default::default()
            },
            GainEdit {
                max_speed_m_s: Some(-1.0),
                ..Default::default()
            },
        ] {
            assert!(bad.apply(&now).is_err(), "{bad:?}");
        }
    }
}
