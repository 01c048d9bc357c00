//! Gyroscope and accelerometer samples as EuRoC records them (`imu0/data.csv`, its
//! `sensor.yaml` with `T_BS` and the noise model). The samples are kept in file order, out of
//! order or not: checking them is the consumer's job, which reports what it drops.

use geometry::rigid::Pose3;
use nalgebra::Vector3;
use std::path::Path;

/// One IMU sample: stamp (s), angular rate (rad/s) and specific force (m/s^2) in the IMU's axes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuSample {
    /// Stamp (seconds, the recording's clock).
    pub stamp_s: f64,
    /// Angular rate about the IMU's axes (rad/s).
    pub gyro_rad_s: Vector3<f64>,
    /// Specific force along the IMU's axes (m/s^2; at rest it points up, away from gravity).
    pub accel_m_s2: Vector3<f64>,
}

/// The continuous-time noise model of an IMU (Kalibr's and EuRoC's `sensor.yaml` fields).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuNoise {
    /// rad/s/sqrt(Hz).
    pub gyro_noise_density: f64,
    /// rad/s^2/sqrt(Hz).
    pub gyro_random_walk: f64,
    /// m/s^2/sqrt(Hz).
    pub accel_noise_density: f64,
    /// m/s^3/sqrt(Hz).
    pub accel_random_walk: f64,
    /// Sample rate (Hz).
    pub rate_hz: f64,
}

impl Default for ImuNoise {
    /// EuRoC's ADIS16448, a common consumer-grade MEMS IMU.
    fn default() -> Self {
        ImuNoise {
            gyro_noise_density: 1.6968e-4,
            gyro_random_walk: 1.9393e-5,
            accel_noise_density: 2.0e-3,
            accel_random_walk: 3.0e-3,
            rate_hz: 200.0,
        }
    }
}

/// A recording's IMU: its samples in file order, `T_body_imu` and its noise model.
#[derive(Debug, Clone)]
pub struct ImuLog {
    /// The samples, in file order.
    pub samples: Vec<ImuSample>,
    /// `T_body_imu` (`T_BS` of `imu0/sensor.yaml`; identity where it gives none).
    pub body_from_imu: Pose3,
    /// The noise model of `sensor.yaml`, [`ImuNoise::default`]'s values where it lacks one.
    pub noise: ImuNoise,
    /// Rows that were not seven finite numbers.
    pub unreadable_rows: usize,
}

/// The samples' rate from their median spacing (200 Hz when there are too few to tell): for
/// a source that does not say it (a bag's or live topic's messages).
pub fn rate_hz(samples: &[ImuSample]) -> f64 {
    let mut d: Vec<f64> = samples
        .windows(2)
        .map(|w| w[1].stamp_s - w[0].stamp_s)
        .filter(|d| *d > 0.0)
        .collect();
    if d.len() < 10 {
        return 200.0;
    }
    d.sort_by(f64::total_cmp);
    1.0 / d[d.len() / 2]
}

/// EuRoC's `imu0` (beside or inside `mav0`), if the recording has one.
pub fn euroc(dir: &Path) -> Option<ImuLog> {
    let mav0 = if dir.join("mav0").is_dir() {
        dir.join("mav0")
    } else {
        dir.to_path_buf()
    };
    let text = std::fs::read_to_string(mav0.join("imu0/data.csv")).ok()?;
    let mut samples = Vec::new();
    let mut unreadable_rows = 0;
    for line in text
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
    {
        let v: Vec<f64> = line
            .split(',')
            .map_while(|s| s.trim().parse().ok())
            .collect();
        if v.len() == 7 && v.iter().all(|x| x.is_finite()) {
            samples.push(ImuSample {
                stamp_s: v[0] * 1e-9,
                gyro_rad_s: Vector3::new(v[1], v[2], v[3]),
                accel_m_s2: Vector3::new(v[4], v[5], v[6]),
            });
        } else {
            unreadable_rows += 1;
        }
    }
    let yaml = std::fs::read_to_string(mav0.join("imu0/sensor.yaml")).unwrap_or_default();
    // The IMU is the EuRoC body unless its T_BS says otherwise.
    let body_from_imu = yaml
        .find("data:")
        .and_then(|start| {
            let rest = &yaml[start + 5..];
            let end = rest.find(']')?;
            let nums: Vec<f64> = rest[..end]
                .trim_start_matches([' ', '['])
                .split(',')
                .filter_map(|s| s.trim().parse().ok())
                .collect();
            Pose3::from_row_major(&nums)
        })
        .unwrap_or_else(Pose3::identity);
    let field = |name: &str| {
        yaml.lines()
            .find_map(|l| l.trim().strip_prefix(name)?.trim().strip_prefix(':'))
            .and_then(|v| v.split('#').next()?.trim().parse::<f64>().ok())
            .filter(|v| v.is_finite() && *v > 0.0)
    };
    let d = ImuNoise::default();
    let noise = ImuNoise {
        gyro_noise_density: field("gyroscope_noise_density").unwrap_or(d.gyro_noise_density),
        gyro_random_walk: field("gyroscope_random_walk").unwrap_or(d.gyro_random_walk),
        accel_noise_density: field("accelerometer_noise_density").unwrap_or(d.accel_noise_density),
        accel_random_walk: field("accelerometer_random_walk").unwrap_or(d.accel_random_walk),
        rate_hz: field("rate_hz").unwrap_or(d.rate_hz),
    };
    (!samples.is_empty()).then_some(ImuLog {
        samples,
        body_from_imu,
        noise,
        unreadable_rows,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shared_euroc_imu_reads_with_its_noise_model() {
        let dir =
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/euroc-v1-01-micro");
        let imu = euroc(&dir).expect("the shared EuRoC micro has imu0");
        assert_eq!(imu.samples.len(), 29120);
        assert_eq!(imu.unreadable_rows, 0);
        assert_eq!(imu.body_from_imu.translation_m, Vector3::zeros());
        assert_eq!(imu.noise, ImuNoise::default());
        let first = imu.samples[0];
        assert!((first.stamp_s - 1403715273.262143).abs() < 1e-5);
        assert!((first.gyro_rad_s.z - 0.0774926).abs() < 1e-6);
        assert!((first.accel_m_s2.x - 9.0874957).abs() < 1e-6);
    }

    #[test]
    fn unreadable_rows_are_counted_and_the_order_is_kept() {
        let dir = std::env::temp_dir().join(format!("airswarm-imu-{}", std::process::id()));
        std::fs::create_dir_all(dir.join("mav0/imu0")).unwrap();
        std::fs::write(
            dir.join("mav0/imu0/data.csv"),
            "#timestamp,w,w,w,a,a,a\n2000000000,0,0,0.1,0,0,9.8\n1000000000,0,0,0,0,0,9.8\n3000000000,0,0,nan,0,0,9.8\n4000000000,0,0\n",
        )
        .unwrap();
        let imu = euroc(&dir).unwrap();
        assert_eq!(imu.unreadable_rows, 2);
        assert_eq!(
            imu.samples.iter().map(|s| s.stamp_s).collect::<Vec<_>>(),
            vec![2.0, 1.0]
        );
        assert_eq!(imu.body_from_imu, Pose3::identity());
        std::fs::remove_dir_all(&dir).ok();
    }
}
