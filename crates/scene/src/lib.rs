//! What a simulated drone's camera sees: a room (8 m x 8 m x 3 m by default) whose walls,
//! floor, ceiling and a few boxes carry real photographs, so that image features behave as they
//! do on real ones; each picture is ray-cast at the camera's pose through its calibrated model
//! (distortion included) and comes out as packed yuv420p.
//!
//! It owns the room, its textures and the ray casting. It knows cameras and poses; it knows
//! nothing of video streams or drones (the simulator asks it for pictures and encodes them).

#![warn(missing_docs)]

use camera::Camera;
use geometry::Pose;
use std::path::Path;

/// Why the room's photographs could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    /// A photograph could not be read or decoded: its path and the reason.
    #[error("textures: {0}: {1}")]
    Read(String, String),
    /// The folder is missing or holds fewer than three PNG photographs; it is named.
    #[error("no textures in {0}: run scripts/textures in the checkout, or put the PNG photographs in ~/.local/share/airswarm/textures, or set AIRSWARM_TEXTURES to their folder")]
    Missing(String),
}

/// A photograph as planes of Y, U and V (BT.601 limited range), one sample per pixel, with
/// its mip levels: each halves the one before by averaging 2x2 samples.
pub struct Texture {
    /// Width of the full-resolution photograph (pixels).
    pub width: usize,
    /// Height of the full-resolution photograph (pixels).
    pub height: usize,
    /// 1 / sqrt(width * height): a sample's size on a tile of mean size 1 m.
    per_side: f32,
    levels: Vec<Level>,
}

/// One resolution of a photograph. Each plane carries a copy of its first column after its
/// last and of its first row after its last (`stride` = `width` + 1), so a bilinear lookup
/// that wraps round the tile reads its four samples without a bounds check per neighbour.
struct Level {
    width: usize,
    height: usize,
    /// 1 / width and 1 / height: the wrap round the tile multiplies.
    per_width: f32,
    per_height: f32,
    stride: usize,
    y: Vec<u8>,
    u: Vec<u8>,
    v: Vec<u8>,
}

/// A plane of `width` x `height` samples, padded as [`Level`] keeps it.
fn padded(plane: &[u8], width: usize, height: usize) -> Vec<u8> {
    let mut out = Vec::with_capacity((width + 1) * (height + 1));
    for y in (0..height).chain([0]) {
        let row = &plane[y * width..(y + 1) * width];
        out.extend_from_slice(row);
        out.push(row[0]);
    }
    out
}

impl Level {
    fn new(width: usize, height: usize, y: &[u8], u: &[u8], v: &[u8]) -> Level {
        Level {
            width,
            height,
            per_width: 1.0 / width as f32,
            per_height: 1.0 / height as f32,
            stride: width + 1,
            y: padded(y, width, height),
            u: padded(u, width, height),
            v: padded(v, width, height),
        }
    }

    fn halved(&self) -> Level {
        let (w, h) = (self.width / 2, self.height / 2);
        let half = |plane: &[u8]| -> Vec<u8> {
            let mut out = Vec::with_capacity(w * h);
            for y in 0..h {
                for x in 0..w {
                    let at = |dx: usize, dy: usize| {
                        plane[(2 * y + dy) * self.stride + 2 * x + dx] as u16
                    };
                    out.push(((at(0, 0) + at(1, 0) + at(0, 1) + at(1, 1) + 2) / 4) as u8);
                }
            }
            out
        };
        Level::new(w, h, &half(&self.y), &half(&self.u), &half(&self.v))
    }

    /// Draws the pixels `rows` x `cols` of `out`, a block whose corners (top left, top right,
    /// bottom left, bottom right; `span` pixels apart down and across) lie at `corners` in
    /// this level's samples: each pixel's place by bilinear interpolation of the corners',
    /// its samples interpolated bilinearly as [`Level::fetch`] does, chroma at the even rows'
    /// even columns. In fixed point with 8 fractional bits (the weights' own precision),
    /// wrapped round the tile by a subtraction, not a floor, a pixel: the bulk of a picture.
    fn block(
        &self,
        corners: [(f32, f32); 4],
        span: (usize, usize),
        rows: std::ops::Range<usize>,
        cols: std::ops::Range<usize>,
        out: &mut Planes,
    ) {
        let (full_x, full_y) = ((self.width as i32) << 8, (self.height as i32) << 8);
        // One whole number of tiles off every corner: the block then lies within a tile or
        // two of the first, and each pixel wraps by a subtraction or two at most.
        let shift_x = floor(corners[0].0 * self.per_width) * self.width as f32;
        let shift_y = floor(corners[0].1 * self.per_height) * self.height as f32;
        let c = corners.map(|(x, y)| ((x - shift_x) * 256.0, (y - shift_y) * 256.0));
        let (span_r, span_c) = (span.0 as f32, span.1 as f32);
        let wrap = |mut v: i32, full: i32| {
            while v >= full {
                v -= full;
            }
            while v < 0 {
                v += full;
            }
            v
        };
        let chroma_stride = out.width.div_ceil(2);
        for row in rows.clone() {
            let fy = (row - rows.start) as f32 / span_r;
            let left = (
                c[0].0 + (c[2].0 - c[0].0) * fy,
                c[0].1 + (c[2].1 - c[0].1) * fy,
            );
            let right = (
                c[1].0 + (c[3].0 - c[1].0) * fy,
                c[1].1 + (c[3].1 - c[1].1) * fy,
            );
            let round = |v: f32| floor(v + 0.5) as i32;
            let (mut xi, mut yi) = (round(left.0), round(left.1));
            let (sx, sy) = (
                round((right.0 - left.0) / span_c),
                round((right.1 - left.1) / span_c),
            );
            let chroma_row = row.is_multiple_of(2);
            let line = row * out.width;
            let chroma_line = (row / 2) * chroma_stride;
            for col in cols.clone() {
                xi = wrap(xi, full_x);
                yi = wrap(yi, full_y);
                let at = (yi >> 8) as usize * self.stride + (xi >> 8) as usize;
                let below = at + self.stride;
                let (wx, wy) = ((xi & 255) as u32, (yi & 255) as u32);
                let mix = |p: &[u8]| -> u8 {
                    let top = p[at] as u32 * (256 - wx) + p[at + 1] as u32 * wx;
                    let bottom = p[below] as u32 * (256 - wx) + p[below + 1] as u32 * wx;
                    ((top * (256 - wy) + bottom * wy + (1 << 15)) >> 16) as u8
                };
                out.y[line + col] = mix(&self.y);
                if chroma_row && col.is_multiple_of(2) {
                    out.u[chroma_line + col / 2] = mix(&self.u);
                    out.v[chroma_line + col / 2] = mix(&self.v);
                }
                xi += sx;
                yi += sy;
            }
        }
    }

    /// The samples at `(x, y)` in this level's samples (any real numbers: the tile repeats),
    /// interpolated bilinearly; chroma only where `chroma`.
    #[inline]
    fn fetch(&self, x: f32, y: f32, chroma: bool) -> [u8; 3] {
        let (w, h) = (self.width as f32, self.height as f32);
        let x = x - floor(x * self.per_width) * w;
        let y = y - floor(y * self.per_height) * h;
        // Rounding can leave x at w itself: the padding column is column 0 again.
        let (x0, y0) = (
            (x as usize).min(self.width - 1),
            (y as usize).min(self.height - 1),
        );
        let (ax, ay) = ((x - x0 as f32).min(1.0), (y - y0 as f32).min(1.0));
        let at = y0 * self.stride + x0;
        let below = at + self.stride;
        // 8-bit fixed-point weights: integer multiplies, no conversions to float and back.
        let (wx, wy) = ((ax * 256.0) as u32, (ay * 256.0) as u32);
        let mix = |p: &[u8]| -> u8 {
            let top = p[at] as u32 * (256 - wx) + p[at + 1] as u32 * wx;
            let bottom = p[below] as u32 * (256 - wx) + p[below + 1] as u32 * wx;
            ((top * (256 - wy) + bottom * wy + (1 << 15)) >> 16) as u8
        };
        if chroma {
            [mix(&self.y), mix(&self.u), mix(&self.v)]
        } else {
            [mix(&self.y), 128, 128]
        }
    }
}

/// Where a ray met a surface: which face (a wall panel, the floor, the ceiling or a crate's
/// side), its photograph, the position on it in metres (across, up), how often the photograph
/// repeats, and how large one pixel of the camera is there (metres).
#[derive(Clone, Copy)]
struct Surface {
    face: u16,
    texture: usize,
    s: f32,
    t: f32,
    tile: Tile,
    footprint_m: f32,
}

/// How often a photograph repeats on a face (every `across` x `up` metres), with what sampling
/// needs of it worked out once: the reciprocals, and the geometric mean of the two.
#[derive(Clone, Copy)]
struct Tile {
    per_m: (f32, f32),
    mean_m: f32,
}

impl Tile {
    fn new(across_m: f32, up_m: f32) -> Tile {
        Tile {
            per_m: (1.0 / across_m, 1.0 / up_m),
            mean_m: (across_m * up_m).sqrt(),
        }
    }
}

impl Texture {
    /// Reads a PNG (gray or colour, 8 or 16 bits; alpha ignored) and builds its mip levels.
    pub fn load(path: &Path) -> Result<Texture, SceneError> {
        let err = |e: String| SceneError::Read(path.display().to_string(), e);
        let file = std::fs::File::open(path).map_err(|e| err(e.to_string()))?;
        let mut dec = png::Decoder::new(std::io::BufReader::new(file));
        dec.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
        let mut reader = dec.read_info().map_err(|e| err(e.to_string()))?;
        let mut buf = vec![0u8; reader.output_buffer_size()];
        let info = reader
            .next_frame(&mut buf)
            .map_err(|e| err(e.to_string()))?;
        let (w, h) = (info.width as usize, info.height as usize);
        let channels = info.color_type.samples();
        let (mut y, mut u, mut v) = (
            Vec::with_capacity(w * h),
            Vec::with_capacity(w * h),
            Vec::with_capacity(w * h),
        );
        for px in buf[..w * h * channels].chunks(channels) {
            let (r, g, b) = match channels {
                1 | 2 => (px[0], px[0], px[0]),
                _ => (px[0], px[1], px[2]),
            };
            let (r, g, b) = (r as f32, g as f32, b as f32);
            y.push((16.0 + 0.257 * r + 0.504 * g + 0.098 * b).round() as u8);
            u.push(
                (128.0 - 0.148 * r - 0.291 * g + 0.439 * b)
                    .round()
                    .clamp(0.0, 255.0) as u8,
            );
            v.push(
                (128.0 + 0.439 * r - 0.368 * g - 0.071 * b)
                    .round()
                    .clamp(0.0, 255.0) as u8,
            );
        }
        let mut levels = vec![Level::new(w, h, &y, &u, &v)];
        while let Some(last) = levels.last().filter(|l| l.width >= 16 && l.height >= 16) {
            let next = last.halved();
            levels.push(next);
        }
        Ok(Texture {
            width: w,
            height: h,
            per_side: 1.0 / ((w * h) as f32).sqrt(),
            levels,
        })
    }

    /// The photograph at (`s`, `t`) metres of a surface it tiles as `tile` says (across, up),
    /// averaged over `footprint_m` as a camera pixel averages what it sees: the mip level whose
    /// samples are that large, interpolated bilinearly. Point samples instead would alias (a
    /// 512-pixel photograph on a 2 m panel is 4 mm a sample, a pixel 4 m away 9 mm) and show
    /// blocks up close, and both make corners jump between pictures that hardly moved.
    /// Chroma only where `chroma` (yuv420p keeps one in four).
    fn sample(&self, s: f32, t: f32, tile: &Tile, footprint_m: f32, chroma: bool) -> [u8; 3] {
        let lod = self.lod(tile, footprint_m);
        let (x, y) = self.texels(lod, s, t, tile);
        self.levels[lod].fetch(x, y, chroma)
    }

    /// The mip level for samples of `footprint_m` on a face tiled as `tile`: the one nearest
    /// in log scale, 2^(L - 1/2) <= footprint / texel < 2^(L + 1/2).
    fn lod(&self, tile: &Tile, footprint_m: f32) -> usize {
        let texel_m = tile.mean_m * self.per_side;
        let mut reach = footprint_m / (texel_m * std::f32::consts::SQRT_2);
        let mut lod = 0;
        while reach >= 1.0 && lod + 1 < self.levels.len() {
            reach *= 0.5;
            lod += 1;
        }
        lod
    }

    /// Where (`s`, `t`) metres of a face tiled as `tile` lie in level `lod`'s samples (x right,
    /// y down, sample centres at whole numbers), not yet wrapped round the tile.
    fn texels(&self, lod: usize, s: f32, t: f32, tile: &Tile) -> (f32, f32) {
        let l = &self.levels[lod];
        (
            s * tile.per_m.0 * l.width as f32 - 0.5,
            -t * tile.per_m.1 * l.height as f32 - 0.5,
        )
    }
}

/// `x.floor()` for the texture coordinates (well within `i32`): without SSE4.1, which
/// x86-64's baseline lacks, `f32::floor` is a call into libm, which took a twentieth of a
/// rendered picture.
#[inline]
fn floor(x: f32) -> f32 {
    let t = x as i32 as f32;
    if t > x {
        t - 1.0
    } else {
        t
    }
}

/// The pixels between the rays a picture casts ([`Scene::render`]): one in this many rows and
/// columns is cast.
const BLOCK: usize = 4;

/// A picture being drawn, as the three planes of yuv420p.
struct Planes {
    width: usize,
    y: Vec<u8>,
    u: Vec<u8>,
    v: Vec<u8>,
}

impl Planes {
    fn new(width: usize, height: usize) -> Planes {
        let chroma = width.div_ceil(2) * height.div_ceil(2);
        Planes {
            width,
            y: vec![0; width * height],
            u: vec![128; chroma],
            v: vec![128; chroma],
        }
    }

    /// Pixel (`row`, `col`) is `yuv`; its chroma is the chroma sample's where `chroma`.
    #[inline]
    fn set(&mut self, row: usize, col: usize, yuv: [u8; 3], chroma: bool) {
        self.y[row * self.width + col] = yuv[0];
        if chroma {
            self.set_chroma(row, col, yuv);
        }
    }

    /// The chroma sample of pixel (`row`, `col`), both even, is `yuv`'s.
    #[inline]
    fn set_chroma(&mut self, row: usize, col: usize, yuv: [u8; 3]) {
        let at = (row / 2) * self.width.div_ceil(2) + col / 2;
        self.u[at] = yuv[1];
        self.v[at] = yuv[2];
    }

    fn into_yuv420p(mut self) -> Vec<u8> {
        self.y.extend_from_slice(&self.u);
        self.y.extend_from_slice(&self.v);
        self.y
    }
}

/// Face numbers past the sixteen wall panels (four walls, four panels each).
const FACE_FLOOR: u16 = 16;
const FACE_CEILING: u16 = 17;
const FACE_CRATES: u16 = 18;

/// An axis-aligned box on the floor.
struct Crate {
    min: [f32; 3],
    max: [f32; 3],
    texture: usize,
}

/// The room: its walls, floor, ceiling and boxes with their photographs, ready to render.
pub struct Scene {
    /// The room's inside: min and max corners.
    min: [f32; 3],
    max: [f32; 3],
    textures: Vec<Texture>,
    /// Texture per wall panel (walls -x, +x, -y, +y, each in 2 m panels), floor, ceiling.
    /// A panel past the number of photographs shows one mirrored, so no two walls look alike
    /// (a localizer would otherwise mistake one for the other).
    walls: [Vec<(usize, bool)>; 4],
    floor: usize,
    ceiling: usize,
    crates: Vec<Crate>,
    tiles: Tiles,
}

/// How each kind of face repeats its photograph.
struct Tiles {
    /// A 2 m panel, floor to ceiling.
    walls: Tile,
    floor: Tile,
    ceiling: Tile,
    crates: Tile,
}

/// Per pixel, the ray through it in the camera frame (x right, y down, z forward), distortion
/// undone; cached per camera.
pub struct Rays {
    /// The camera whose pixels the rays go through; it sets the rendered picture's size.
    pub camera: Camera,
    dirs: Vec<[f32; 3]>,
}

impl Rays {
    /// Casts (undistorts) the ray of every pixel of `camera`.
    pub fn new(camera: Camera) -> Rays {
        let (w, h) = (camera.width as usize, camera.height as usize);
        let mut dirs = Vec::with_capacity(w * h);
        for v in 0..h {
            for u in 0..w {
                let (x, y) = camera.undistort_point(u as f64, v as f64);
                dirs.push([x as f32, y as f32, 1.0]);
            }
        }
        Rays { camera, dirs }
    }
}

/// The folder of photographs: `AIRSWARM_TEXTURES`, else the first of [`texture_dirs`] that
/// exists (the first of them when none does, for the error to name).
pub fn texture_dir() -> std::path::PathBuf {
    if let Some(d) = std::env::var_os("AIRSWARM_TEXTURES") {
        return d.into();
    }
    let places = texture_dirs();
    places
        .iter()
        .find(|d| d.is_dir())
        .or(places.first())
        .cloned()
        .unwrap_or_else(|| ".textures".into())
}

/// Where the photographs are looked for: `.textures` in the current folder or above it (a
/// checkout), beside the program or above it (`target/release/airswarm` run from anywhere
/// finds its checkout's), then the user's data folder (`$XDG_DATA_HOME/airswarm/textures`, by
/// default `~/.local/share/airswarm/textures`).
pub fn texture_dirs() -> Vec<std::path::PathBuf> {
    let mut out = Vec::new();
    let mut above = |start: Option<std::path::PathBuf>| {
        let mut here = start;
        while let Some(dir) = here {
            out.push(dir.join(".textures"));
            here = dir.parent().map(Path::to_path_buf);
        }
    };
    above(std::env::current_dir().ok());
    above(
        std::env::current_exe()
            .ok()
            .and_then(|e| e.parent().map(Path::to_path_buf)),
    );
    let data = std::env::var_os("XDG_DATA_HOME")
        .map(std::path::PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| Path::new(&h).join(".local/share")));
    if let Some(d) = data {
        out.push(d.join("airswarm/textures"));
    }
    out
}

impl Scene {
    /// The default room with the photographs of `dir` (PNG files, sorted by name).
    pub fn room(dir: &Path) -> Result<Scene, SceneError> {
        let mut files: Vec<_> = std::fs::read_dir(dir)
            .map_err(|_| SceneError::Missing(dir.display().to_string()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "png"))
            .collect();
        files.sort();
        if files.len() < 3 {
            return Err(SceneError::Missing(dir.display().to_string()));
        }
        let textures = files
            .iter()
            .map(|f| Texture::load(f))
            .collect::<Result<Vec<_>, _>>()?;
        let n = textures.len();
        let pick = |k: usize| k % n;
        // Four 2 m panels per wall, every panel a different photograph where there are enough.
        let walls = [0, 1, 2, 3].map(|w| {
            (0..4)
                .map(|p| (pick(w * 4 + p), (w * 4 + p) / n % 2 == 1))
                .collect()
        });
        let crates = vec![
            Crate {
                min: [1.6, 1.2, 0.0],
                max: [2.4, 2.0, 0.8],
                texture: pick(3),
            },
            Crate {
                min: [-2.6, -2.4, 0.0],
                max: [-1.8, -1.6, 0.6],
                texture: pick(6),
            },
            Crate {
                min: [2.2, -2.8, 0.0],
                max: [2.8, -2.2, 1.2],
                texture: pick(9),
            },
        ];
        let (min, max) = ([-4.0, -4.0, 0.0], [4.0, 4.0, 3.0]);
        Ok(Scene {
            min,
            max,
            tiles: Tiles {
                walls: Tile::new(2.0, max[2] - min[2]),
                floor: Tile::new(1.5, 1.5),
                ceiling: Tile::new(2.0, 2.0),
                crates: Tile::new(0.8, 0.8),
            },
            textures,
            walls,
            floor: pick(7),
            ceiling: pick(10),
            crates,
        })
    }

    /// What a camera at `pose` sees (the camera looks along the body's x axis, image right is
    /// body -y, image down body -z), as packed yuv420p of the rays' camera size.
    pub fn render(&self, rays: &Rays, pose: &Pose) -> (usize, usize, Vec<u8>) {
        self.render_with(rays, pose, (0.0, 0.0), false)
    }

    /// [`Scene::render`] from a camera fixed to a body tilted by `pitch_deg` (nose up) and
    /// `roll_deg` (right side down), aerospace signs, after its yaw: a drone's camera with no
    /// gimbal.
    pub fn render_tilted(
        &self,
        rays: &Rays,
        pose: &Pose,
        pitch_deg: f64,
        roll_deg: f64,
    ) -> (usize, usize, Vec<u8>) {
        self.render_with(rays, pose, (pitch_deg, roll_deg), false)
    }

    /// [`Scene::render`]; with `every_pixel` each pixel's ray is cast. Else only the rays of a
    /// lattice every [`BLOCK`] rows and columns are, and the pixels of a block whose four
    /// corners lie on one face take their place on it by bilinear interpolation of the
    /// corners' (over four pixels perspective and the lens bend it by a few hundredths of a
    /// texture sample); a block across an edge is cast pixel by pixel. A tenth of the rays,
    /// the same picture but for rounding.
    fn render_with(
        &self,
        rays: &Rays,
        pose: &Pose,
        (pitch_deg, roll_deg): (f64, f64),
        every_pixel: bool,
    ) -> (usize, usize, Vec<u8>) {
        let (w, h) = (rays.camera.width as usize, rays.camera.height as usize);
        // World from body (x forward, y left, z up): yaw about z, then nose up (about -y), then
        // right side down (about x).
        let (sy, cy) = pose.yaw_rad.sin_cos();
        let (sp, cp) = (-pitch_deg.to_radians()).sin_cos();
        let (sr, cr) = roll_deg.to_radians().sin_cos();
        let yaw = [[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]];
        let pitch = [[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]];
        let roll = [[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]];
        let mul = |a: [[f64; 3]; 3], b: [[f64; 3]; 3]| -> [[f64; 3]; 3] {
            std::array::from_fn(|i| {
                std::array::from_fn(|j| (0..3).map(|k| a[i][k] * b[k][j]).sum())
            })
        };
        let m = mul(mul(yaw, pitch), roll).map(|row| row.map(|v| v as f32));
        let o = [
            pose.position_m.x as f32,
            pose.position_m.y as f32,
            pose.position_m.z as f32,
        ];
        // One pixel's angle (the distortion changes it by a few per cent at the edges).
        let pixel_rad = (1.0 / rays.camera.fx) as f32;
        let cast = |row: usize, col: usize| -> Surface {
            let [x, y, z] = rays.dirs[row * w + col];
            // Camera to body (forward z, right -y, down -z), then into the world.
            let (bx, by, bz) = (z, -x, -y);
            let d = m.map(|row| row[0] * bx + row[1] * by + row[2] * bz);
            self.hit(o, d, pixel_rad)
        };
        let mut out = Planes::new(w, h);
        let put = |out: &mut Planes, row: usize, col: usize, hit: &Surface| {
            let chroma = row.is_multiple_of(2) && col.is_multiple_of(2);
            let yuv =
                self.textures[hit.texture].sample(hit.s, hit.t, &hit.tile, hit.footprint_m, chroma);
            out.set(row, col, yuv, chroma);
        };
        if every_pixel || w < 2 || h < 2 {
            for row in 0..h {
                for col in 0..w {
                    put(&mut out, row, col, &cast(row, col));
                }
            }
            return (w, h, out.into_yuv420p());
        }
        // Lattice lines every BLOCK pixels and at the last one; a block spans two lines and
        // draws the pixels from the first up to the next (the last line too, at the end).
        let lines = |n: usize| -> Vec<usize> {
            let mut at: Vec<usize> = (0..n).step_by(BLOCK).collect();
            if at.last() != Some(&(n - 1)) {
                at.push(n - 1);
            }
            at
        };
        let (rows, cols) = (lines(h), lines(w));
        let cast_line =
            |row: usize| -> Vec<Surface> { cols.iter().map(|&c| cast(row, c)).collect() };
        let mut upper = cast_line(0);
        for pair in rows.windows(2) {
            let (r0, r1) = (pair[0], pair[1]);
            let lower = cast_line(r1);
            let row_end = if r1 == h - 1 { r1 + 1 } else { r1 };
            for k in 0..cols.len() - 1 {
                let (c0, c1) = (cols[k], cols[k + 1]);
                let col_end = if c1 == w - 1 { c1 + 1 } else { c1 };
                let corners = [&upper[k], &upper[k + 1], &lower[k], &lower[k + 1]];
                let face = corners[0].face;
                if corners.iter().any(|h| h.face != face) {
                    for row in r0..row_end {
                        for col in c0..col_end {
                            put(&mut out, row, col, &cast(row, col));
                        }
                    }
                    continue;
                }
                let texture = &self.textures[corners[0].texture];
                let tile = corners[0].tile;
                let lods = corners.map(|h| texture.lod(&tile, h.footprint_m));
                let (span_r, span_c) = ((r1 - r0) as f32, (c1 - c0) as f32);
                if lods.iter().any(|&l| l != lods[0]) {
                    // Across a change of mip level (rare): each pixel picks its own.
                    for row in r0..row_end {
                        let fy = (row - r0) as f32 / span_r;
                        for col in c0..col_end {
                            let fx = (col - c0) as f32 / span_c;
                            let mix = |f: fn(&Surface) -> f32| {
                                let top = f(corners[0]) + (f(corners[1]) - f(corners[0])) * fx;
                                let bottom = f(corners[2]) + (f(corners[3]) - f(corners[2])) * fx;
                                top + (bottom - top) * fy
                            };
                            let hit = Surface {
                                s: mix(|h| h.s),
                                t: mix(|h| h.t),
                                footprint_m: mix(|h| h.footprint_m),
                                ..*corners[0]
                            };
                            put(&mut out, row, col, &hit);
                        }
                    }
                    continue;
                }
                let at = corners.map(|h| texture.texels(lods[0], h.s, h.t, &tile));
                texture.levels[lods[0]].block(
                    at,
                    (r1 - r0, c1 - c0),
                    r0..row_end,
                    c0..col_end,
                    &mut out,
                );
            }
            upper = lower;
        }
        (w, h, out.into_yuv420p())
    }

    /// The surface a ray from `o` along `d` meets first, and how large a pixel of `pixel_rad`
    /// is there: its distance times its angle, stretched by the incidence (the geometric mean
    /// of the two axes of its ellipse).
    fn hit(&self, o: [f32; 3], d: [f32; 3], pixel_rad: f32) -> Surface {
        // The room's inside: the nearest wall the ray leaves through.
        let mut best_t = f32::INFINITY;
        let mut axis = 0;
        // One division per axis for the walls and every crate's slabs.
        let inv = [1.0 / d[0], 1.0 / d[1], 1.0 / d[2]];
        for a in 0..3 {
            if d[a].abs() > 1e-9 {
                let bound = if d[a] > 0.0 { self.max[a] } else { self.min[a] };
                let t = (bound - o[a]) * inv[a];
                if t > 0.0 && t < best_t {
                    best_t = t;
                    axis = a;
                }
            }
        }
        let mut hit_crate: Option<(usize, usize)> = None;
        for (k, b) in self.crates.iter().enumerate() {
            // A level or rising ray from above a crate cannot meet it (the slab test below
            // would say so too, at three divisions): half the picture of a drone in the air.
            if d[2] >= 0.0 && o[2] > b.max[2] {
                continue;
            }
            let (mut t0, mut t1, mut enter) = (0.0f32, best_t, 0usize);
            let mut inside = true;
            for a in 0..3 {
                if d[a].abs() < 1e-9 {
                    if o[a] < b.min[a] || o[a] > b.max[a] {
                        inside = false;
                        break;
                    }
                    continue;
                }
                let (mut n, mut f) = ((b.min[a] - o[a]) * inv[a], (b.max[a] - o[a]) * inv[a]);
                if n > f {
                    std::mem::swap(&mut n, &mut f);
                }
                if n > t0 {
                    t0 = n;
                    enter = a;
                }
                t1 = t1.min(f);
                if t0 > t1 {
                    inside = false;
                    break;
                }
            }
            if inside && t0 > 0.0 && t0 < best_t {
                best_t = t0;
                hit_crate = Some((k, enter));
            }
        }
        let p = [
            o[0] + d[0] * best_t,
            o[1] + d[1] * best_t,
            o[2] + d[2] * best_t,
        ];
        let length = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        let footprint =
            |normal: f32| best_t * length * pixel_rad / (normal.abs() / length).max(0.05).sqrt();
        if let Some((k, a)) = hit_crate {
            let b = &self.crates[k];
            let (s, t) = match a {
                0 => (p[1] - b.min[1], p[2]),
                1 => (p[0] - b.min[0], p[2]),
                _ => (p[0] - b.min[0], p[1] - b.min[1]),
            };
            return Surface {
                face: FACE_CRATES + 3 * k as u16 + a as u16,
                texture: b.texture,
                s,
                t,
                tile: self.tiles.crates,
                footprint_m: footprint(d[a]),
            };
        }
        let (face, tex, s, t, tile) = match axis {
            2 if d[2] < 0.0 => (FACE_FLOOR, self.floor, p[0], p[1], self.tiles.floor),
            2 => (FACE_CEILING, self.ceiling, p[0], p[1], self.tiles.ceiling),
            a => {
                // Walls: -x 0, +x 1, -y 2, +y 3; along the wall in 2 m panels, each one
                // photograph from floor to ceiling. Tiled up the wall, the same photograph
                // would be seen twice, 2 m apart, and a localizer could not tell which.
                let wall = 2 * a + usize::from(d[a] > 0.0);
                let along = if a == 0 {
                    p[1] - self.min[1]
                } else {
                    p[0] - self.min[0]
                };
                let panel = (floor(along / 2.0).max(0.0) as usize).min(3);
                let (tex, mirrored) = self.walls[wall][panel];
                (
                    (4 * wall + panel) as u16,
                    tex,
                    if mirrored { -along } else { along },
                    p[2],
                    self.tiles.walls,
                )
            }
        };
        Surface {
            face,
            texture: tex,
            s,
            t,
            tile,
            footprint_m: footprint(d[axis]),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scene() -> Option<Scene> {
        // The photographs come from scripts/textures; the test command fetches them.
        Scene::room(&texture_dir()).ok()
    }

    #[test]
    fn the_photographs_are_looked_for_beside_the_program_and_in_the_users_data() {
        let places = texture_dirs();
        // This test runs from target/debug/deps: its checkout's .textures is above the program
        // whatever the current folder.
        let exe = std::env::current_exe().unwrap();
        let checkout = exe.ancestors().nth(4).unwrap().join(".textures");
        assert!(places.contains(&checkout), "{places:?}");
        if std::env::var_os("HOME").is_some() {
            assert!(
                places.last().unwrap().ends_with("airswarm/textures"),
                "{places:?}"
            );
        }
    }

    /// The room, and a Tello camera at a quarter of its size (240x180).
    fn room_and_small_camera() -> (Scene, Rays) {
        let Some(s) = scene() else {
            panic!(
                "no textures in {}: run scripts/textures",
                texture_dir().display()
            )
        };
        let cam = Camera::tello();
        let small = Camera {
            width: 240,
            height: 180,
            fx: cam.fx / 4.0,
            fy: cam.fy / 4.0,
            cx: cam.cx / 4.0,
            cy: cam.cy / 4.0,
            ..cam
        };
        (s, Rays::new(small))
    }

    #[test]
    fn a_nose_up_body_sees_the_room_lower_in_its_picture_and_a_banked_one_turned() {
        let (s, rays) = room_and_small_camera();
        let pose = Pose::new(0.0, 0.0, 1.2, 0.0);
        let level = s.render(&rays, &pose).2;
        assert_eq!(level, s.render_tilted(&rays, &pose, 0.0, 0.0).2);
        // Luma of the middle column, rows 40..140 (clear of the distorted corners).
        let column = |yuv: &[u8], col: usize| -> Vec<f64> {
            (40..140).map(|r| yuv[r * 240 + col] as f64).collect()
        };
        let best_shift = |a: &[f64], b: &[f64]| -> i32 {
            (-15..=15)
                .min_by_key(|&d: &i32| {
                    let n = a.len() as i32;
                    let err: f64 = (15..n - 15)
                        .map(|i| (a[i as usize] - b[(i + d) as usize]).powi(2))
                        .sum();
                    (err * 1e3) as u64
                })
                .unwrap_or(0)
        };
        // 3 deg nose up at fy 230: the room moves about 12 rows down the picture.
        let up = s.render_tilted(&rays, &pose, 3.0, 0.0).2;
        let shift = best_shift(&column(&level, 120), &column(&up, 120));
        assert!(
            (10..=14).contains(&shift),
            "nose up moved the room {shift} rows"
        );
        // 3 deg right side down: the camera's left rises, so the room on the left of the
        // picture moves down, on its right up.
        let banked = s.render_tilted(&rays, &pose, 0.0, 3.0).2;
        let left = best_shift(&column(&level, 40), &column(&banked, 40));
        let right = best_shift(&column(&level, 200), &column(&banked, 200));
        assert!(
            left > 0 && right < 0,
            "banked right: left {left}, right {right}"
        );
    }

    #[test]
    fn the_camera_sees_different_photographs_as_it_turns_and_the_same_when_still() {
        let (s, rays) = room_and_small_camera();
        let a = s.render(&rays, &Pose::new(0.0, 0.0, 1.2, 0.0));
        let b = s.render(&rays, &Pose::new(0.0, 0.0, 1.2, 0.0));
        let c = s.render(&rays, &Pose::new(0.0, 0.0, 1.2, 1.5));
        assert_eq!((a.0, a.1, a.2.len()), (240, 180, 240 * 180 * 3 / 2));
        assert_eq!(a.2, b.2, "rendering is deterministic");
        let luma = 240 * 180;
        let diff: f64 = a.2[..luma]
            .iter()
            .zip(&c.2[..luma])
            .map(|(x, y)| (*x as f64 - *y as f64).abs())
            .sum::<f64>()
            / luma as f64;
        assert!(diff > 20.0, "turning 86 degrees shows another wall: {diff}");
        // Real photographs: lots of texture, not flat colour.
        let mean = a.2[..luma].iter().map(|v| *v as f64).sum::<f64>() / luma as f64;
        let sd = (a.2[..luma]
            .iter()
            .map(|v| (*v as f64 - mean).powi(2))
            .sum::<f64>()
            / luma as f64)
            .sqrt();
        assert!(sd > 20.0, "{sd}");
    }

    #[test]
    fn casting_a_tenth_of_the_rays_gives_the_same_picture_but_for_rounding() {
        let Some(s) = scene() else {
            panic!(
                "no textures in {}: run scripts/textures",
                texture_dir().display()
            )
        };
        let rays = Rays::new(Camera::tello().scaled(480, 360));
        // Facing the wall, the floor and a crate close up, and into a corner.
        for pose in [
            Pose::new(0.0, -1.0, 1.2, 0.0),
            Pose::new(1.2, 0.5, 0.4, 0.3),
            Pose::new(3.0, 3.0, 2.5, 0.8),
        ] {
            let (_, _, fast) = s.render_with(&rays, &pose, (0.0, 0.0), false);
            let (_, _, exact) = s.render_with(&rays, &pose, (0.0, 0.0), true);
            let luma = 480 * 360;
            // Luma, then chroma (a quarter as many samples).
            for (name, range) in [("luma", 0..luma), ("chroma", luma..fast.len())] {
                let n = range.len();
                let diffs: Vec<i32> = fast[range.clone()]
                    .iter()
                    .zip(&exact[range])
                    .map(|(a, b)| (*a as i32 - *b as i32).abs())
                    .collect();
                let mean = diffs.iter().sum::<i32>() as f64 / n as f64;
                let off = diffs.iter().filter(|d| **d > 8).count();
                eprintln!("{pose:?} {name}: mean {mean:.3}, {off} off");
                // Rounding moves a sample by a level or two; no pixel shows another surface.
                assert!(
                    mean < 1.0 && off < n / 500,
                    "{pose:?} {name}: mean {mean}, {off} samples off"
                );
            }
        }
    }

    #[test]
    fn a_missing_texture_folder_says_what_to_run() {
        let e = Scene::room(Path::new("/nonexistent"))
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(e.contains("scripts/textures"), "{e}");
    }
}
