//! What a simulated drone's camera sees at a pose (`airswarm video render`): the room
//! rendered and H.264-encoded as the simulator streams it, timed per picture.

use crate::shim::{Context, Result};

/// A rendered view and what it cost.
#[derive(Debug, Clone)]
pub struct CameraView {
    /// The picture, as the simulator encodes it.
    pub picture: video::Picture,
    /// Rendering, mean per picture.
    pub render_ms: f64,
    /// Encoding at the simulator's settings, mean per picture.
    pub encode_ms: f64,
    /// Bytes of H.264 over all rounds.
    pub bytes: usize,
    /// Pictures rendered and encoded to time it.
    pub rounds: usize,
}

impl std::fmt::Display for CameraView {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let p = &self.picture;
        write!(
            f,
            "{}x{}: render {:.1} ms, encode {:.1} ms per picture ({} bytes for {})",
            p.width, p.height, self.render_ms, self.encode_ms, self.bytes, self.rounds
        )
    }
}

/// Renders the room from the Tello's camera scaled to `width` x `height` at `pose`, ten times
/// each for the render and for the encode.
pub fn render(width: u32, height: u32, pose: &geometry::Pose) -> Result<CameraView> {
    let scene = scene::Scene::room(&scene::texture_dir()).context("the room")?;
    let rays = scene::Rays::new(camera::Camera::tello().scaled(width, height));
    let rounds = 10;
    let t = std::time::Instant::now();
    let mut pic = None;
    for _ in 0..rounds {
        pic = Some(scene.render(&rays, pose));
    }
    let render_ms = t.elapsed().as_secs_f64() * 1000.0 / rounds as f64;
    let (w, h, yuv) = pic.context("rendered")?;
    let picture = video::Picture {
        width: w,
        height: h,
        yuv420p: yuv,
        damaged: false,
    };
    let mut enc = video::encoder::Encoder::new(w, h, 30, 30, 2_000_000).context("encoder")?;
    let t = std::time::Instant::now();
    let mut bytes = 0;
    for _ in 0..rounds {
        let units = enc.encode(&picture).context("encoding")?;
        bytes += units.iter().map(|a| a.len()).sum::<usize>();
    }
    Ok(CameraView {
        picture,
        render_ms,
        encode_ms: t.elapsed().as_secs_f64() * 1000.0 / rounds as f64,
        bytes,
        rounds,
    })
}
