//! The paper's pose source (`airswarm run --video --map MAP`): every drone's decoded pictures
//! relocalized against the one shared map and published as that drone's pose. Each drone has
//! its own [`reloc::Tracker`]: per frame with no state between pictures (the paper's way), or
//! tracking from the pose its last fixes predict with the per-frame solve behind it. A frame that does not localize publishes nothing. Only the newest
//! picture is solved: a slow solve skips pictures, it never queues them. A pose is stamped with
//! when its picture was taken, as near as the station knows: its arrival less the video link's
//! latency ([`LiveReloc::with_latency`]), so the controller can carry it forward to now.

use camera::Camera;
use control::{PoseSample, PoseStats};
use reloc::{Estimator, RelocOptions, Relocalizer, Tracker};
use std::path::Path;
use std::sync::atomic::Ordering;
use std::sync::Arc;
use tokio::sync::watch;

/// Why the relocalization could not start.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    /// The map file could not be read.
    #[error("loading {path}: {source}")]
    Map {
        /// The file.
        path: String,
        /// Why.
        source: map::file::MapFileError,
    },
    /// The map's vocabulary or features could not be set up for relocalization.
    #[error(transparent)]
    Vision(#[from] vision::VisionError),
}

/// One picture's pose and how well it was found.
#[derive(Debug, Clone, Copy)]
pub struct Fix {
    /// The body's pose, stamped with the picture's capture.
    pub sample: PoseSample,
    /// Map points the pose agrees with.
    pub inliers: usize,
}

/// The map and the calibration every drone's camera is relocalized with.
pub struct LiveReloc {
    relocalizer: Arc<Relocalizer>,
    camera: Option<Camera>,
    estimator: Estimator,
    latency: std::time::Duration,
}

pub use geometry::mounting::body_pose;

impl LiveReloc {
    /// The map at `map`; `camera` is the calibration (None: the Tello's, scaled to each stream).
    pub fn load(
        map: &Path,
        camera: Option<Camera>,
        estimator: Estimator,
    ) -> Result<LiveReloc, LiveError> {
        let m = map::file::load(map).map_err(|source| LiveError::Map {
            path: map.display().to_string(),
            source,
        })?;
        Ok(LiveReloc::from_map(m, camera, estimator))
    }

    /// `map`, already loaded (a worker's, received over ROS 2).
    pub fn from_map(map: map::Map, camera: Option<Camera>, estimator: Estimator) -> LiveReloc {
        LiveReloc {
            relocalizer: Arc::new(Relocalizer::new(Arc::new(map), RelocOptions::default())),
            camera,
            estimator,
            latency: std::time::Duration::ZERO,
        }
    }

    /// The map every picture is relocalized against.
    pub fn map(&self) -> &map::Map {
        self.relocalizer.map()
    }

    /// The video link's mean delay from capture to arrival (the Tello's: about 174 ms, the
    /// paper's Table II; `airswarm latency --video` measures it): poses are stamped that much
    /// before their picture arrived.
    pub fn with_latency(mut self, latency: std::time::Duration) -> LiveReloc {
        self.latency = latency;
        self
    }

    /// The capture-to-arrival delay poses are stamped back by.
    pub fn latency(&self) -> std::time::Duration {
        self.latency
    }

    /// Relocalizes each newest picture of `frames` (older ones are skipped, never queued) and
    /// sends the pose, stamped as the crate's doc says.
    pub fn spawn(
        &self,
        frames: watch::Receiver<Option<video::receiver::Frame>>,
        poses: watch::Sender<Option<PoseSample>>,
    ) -> Arc<PoseStats> {
        self.spawn_fixes(frames, move |fix| {
            let _ = poses.send(Some(fix.sample));
        })
    }

    /// [`LiveReloc::spawn`], handing each fix with its quality to `on_fix` (on the runtime's
    /// thread: keep it quick).
    pub fn spawn_fixes(
        &self,
        mut frames: watch::Receiver<Option<video::receiver::Frame>>,
        mut on_fix: impl FnMut(Fix) + Send + 'static,
    ) -> Arc<PoseStats> {
        let stats = Arc::new(PoseStats::default());
        let (fixed, out) = (self.camera.clone(), stats.clone());
        let mut tracker = Some(Tracker::new(self.relocalizer.clone(), self.estimator));
        let (reloc, estimator) = (self.relocalizer.clone(), self.estimator);
        let started = std::time::Instant::now();
        let latency = self.latency;
        tokio::spawn(async move {
            let mut camera: Option<Camera> = None;
            while frames.changed().await.is_ok() {
                let Some(frame) = frames.borrow_and_update().clone() else {
                    continue;
                };
                let (w, h) = (frame.picture.width as u32, frame.picture.height as u32);
                if camera
                    .as_ref()
                    .is_none_or(|c| (c.width, c.height) != (w, h))
                {
                    // The stream's calibration: the given one, else the Tello's scaled to the
                    // stream.
                    camera = Some(match &fixed {
                        Some(c) => c.at_size(w, h),
                        None => Camera::tello().scaled(w, h),
                    });
                }
                let Some(cam) = camera.clone() else { continue };
                let pic = frame.picture.clone();
                let stamp_s = frame
                    .arrival
                    .saturating_duration_since(started)
                    .as_secs_f64();
                // The tracker goes to the blocking pool with the picture and comes back with it.
                let mut t = tracker
                    .take()
                    .unwrap_or_else(|| Tracker::new(reloc.clone(), estimator));
                let solved = tokio::task::spawn_blocking(move || {
                    let t0 = std::time::Instant::now();
                    let gray = vision::Gray {
                        width: pic.width,
                        height: pic.height,
                        data: pic.gray(),
                    };
                    let r = t.next(gray, &cam, stamp_s);
                    (t, r, t0.elapsed())
                })
                .await;
                out.frames.fetch_add(1, Ordering::Relaxed);
                let Ok((t, solved, took)) = solved else {
                    continue;
                };
                out.solve_us
                    .fetch_add(took.as_micros() as u64, Ordering::Relaxed);
                tracker = Some(t);
                if let Ok(r) = solved {
                    if let Some(world_from_camera) = r.world_from_camera {
                        out.localized.fetch_add(1, Ordering::Relaxed);
                        out.inliers.fetch_add(r.inliers as u64, Ordering::Relaxed);
                        on_fix(Fix {
                            sample: PoseSample {
                                pose: body_pose(&world_from_camera),
                                measured: frame
                                    .arrival
                                    .checked_sub(latency)
                                    .unwrap_or(frame.arrival),
                            },
                            inliers: r.inliers,
                        });
                    }
                }
            }
        });
        stats
    }
}
