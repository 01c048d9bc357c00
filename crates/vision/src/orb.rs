//! ORB in Rust: FAST-9 corners on a scale pyramid, spread over a grid of cells on each level,
//! oriented by their intensity centroid and described by 256 rotated intensity tests on a
//! smoothed patch (Rublee et al., ICCV 2011). It replaces OpenCV's ORB, which spent most of a
//! picture's time budget (54 ms at 960x720 on this project's 2-core machine) building its
//! pyramid twice and blurring whole levels one pixel at a time; here the per-pixel passes are
//! written over 32-pixel lanes that the compiler turns into SIMD, and the pyramid's horizontal
//! resampling, a gather no compiler vectorizes, uses SSSE3's byte shuffle.

use crate::{Descriptor, Features, Gray, Keypoint, OrbOptions, VisionError};

/// FAST's circle of radius 3, clockwise from the top.
const CIRCLE: [(i32, i32); 16] = [
    (0, -3),
    (1, -3),
    (2, -2),
    (3, -1),
    (3, 0),
    (3, 1),
    (2, 2),
    (1, 3),
    (0, 3),
    (-1, 3),
    (-2, 2),
    (-3, 1),
    (-3, 0),
    (-3, -1),
    (-2, -2),
    (-1, -3),
];
/// Radius of the patch whose intensity centroid orients a keypoint.
const HALF_PATCH: i32 = 15;
/// The descriptor's test points lie within this radius, so that rotated they stay in the patch.
const TEST_RADIUS: f32 = 13.0;
/// Keypoints keep this far from a level's edges: the patch, plus the blur's reach.
const EDGE: usize = 16;
/// Pixels tested at once; the compiler maps these loops onto vector registers.
const LANES: usize = 32;
/// The rotated test pattern is tabulated for this many orientations (4 degrees apart: the
/// farthest test point moves under half a pixel).
const ANGLE_BINS: usize = 90;
/// 7-tap Gaussian of sigma 2 (what OpenCV's ORB blurs with), in 1/256ths.
const BLUR: [u16; 7] = [18, 33, 49, 56, 49, 33, 18];

/// Runs `$body` compiled for AVX2 where the CPU has it (twice the lanes of the SSE2 baseline
/// every x86-64 has), else as built.
macro_rules! with_avx2 {
    ($name:ident, fn($($arg:ident: $ty:ty),* $(,)?), $body:path) => {
        fn $name($($arg: $ty),*) {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx2")]
                fn wide($($arg: $ty),*) {
                    $body($($arg),*)
                }
                if std::arch::is_x86_feature_detected!("avx2") {
                    // SAFETY: the CPU has AVX2, checked on the line above.
                    #[allow(unsafe_code)]
                    unsafe { wide($($arg),*) };
                    return;
                }
            }
            $body($($arg),*)
        }
    };
}

/// An ORB extractor. It keeps its pyramid's buffers between pictures; make one per thread.
pub struct Orb {
    options: OrbOptions,
    /// Per orientation bin, the 256 tests' point pairs `(du1, dv1, du2, dv2)`, rotated.
    tests: Vec<[[i8; 4]; 256]>,
    /// The orientation patch's mask.
    patch: Patch,
    levels: Vec<Level>,
}

#[derive(Default)]
struct Level {
    width: usize,
    height: usize,
    image: Vec<u8>,
    /// FAST score of each pixel (0: not a corner), for non-maximum suppression.
    score: Vec<u8>,
    /// Scratch for the horizontal blur pass, then the blurred level.
    scratch: Vec<u8>,
    blurred: Vec<u8>,
    /// Per orientation bin, each test's two pixels as offsets in this level's rows (made once
    /// per level width, so describing a keypoint does no address arithmetic).
    tests_at: Vec<[[i32; 2]; 256]>,
    tests_width: usize,
}

impl Level {
    fn place_tests(&mut self, tests: &[[[i8; 4]; 256]]) {
        if self.tests_width == self.width && self.tests_at.len() == tests.len() {
            return;
        }
        let w = self.width as i32;
        self.tests_at = tests
            .iter()
            .map(|bin| {
                let mut at = [[0i32; 2]; 256];
                for (a, t) in at.iter_mut().zip(bin) {
                    *a = [t[1] as i32 * w + t[0] as i32, t[3] as i32 * w + t[2] as i32];
                }
                at
            })
            .collect();
        self.tests_width = self.width;
    }
}

/// A corner found on one level, in that level's pixels.
#[derive(Clone, Copy)]
struct Corner {
    /// On its level, and where that is in the picture (level 0).
    x: u16,
    y: u16,
    level: u8,
    at: (f32, f32),
    /// FAST score: what corners are kept by.
    rank: u8,
}

impl Orb {
    /// An extractor with these options (and its rotated test pattern); [`VisionError::Invalid`]
    /// when a count is 0, the scale factor is not above 1 or the FAST threshold is 0.
    pub fn new(options: OrbOptions) -> Result<Orb, VisionError> {
        if options.features == 0
            || options.levels == 0
            || options.scale_factor <= 1.0
            || options.grid.0 == 0
            || options.grid.1 == 0
            || options.fast_threshold == 0
        {
            return Err(VisionError::Invalid(
                "ORB needs features > 0, levels > 0, scale factor > 1, a grid of at least 1x1 \
                 and a FAST threshold > 0"
                    .into(),
            ));
        }
        let pattern = test_pattern();
        let tests = (0..ANGLE_BINS)
            .map(|bin| {
                let a = (bin as f32 * 360.0 / ANGLE_BINS as f32).to_radians();
                let (s, c) = a.sin_cos();
                let rot = |x: f32, y: f32| ((x * c - y * s).round(), (x * s + y * c).round());
                let mut t = [[0i8; 4]; 256];
                for (out, p) in t.iter_mut().zip(&pattern) {
                    let (u1, v1) = rot(p[0], p[1]);
                    let (u2, v2) = rot(p[2], p[3]);
                    *out = [u1 as i8, v1 as i8, u2 as i8, v2 as i8];
                }
                t
            })
            .collect();
        Ok(Orb {
            options,
            tests,
            patch: Patch::new(),
            levels: Vec::new(),
        })
    }

    /// The options it was made with.
    pub fn options(&self) -> &OrbOptions {
        &self.options
    }

    /// Detects keypoints and computes their descriptors.
    pub fn extract(&mut self, image: Gray<'_>) -> Result<Features, VisionError> {
        if image.width * image.height != image.data.len() || image.width == 0 {
            return Err(VisionError::ImageSize {
                width: image.width,
                height: image.height,
                len: image.data.len(),
            });
        }
        self.build_pyramid(image);
        let o = self.options;
        // Each level's share of the features falls with its area (as in OpenCV and ORB-SLAM);
        // what a level cannot fill passes to the next. Within a level, each cell of the grid
        // keeps its part by FAST score. (Ranking by Harris response instead, as OpenCV's ORB
        // does, or choosing across levels, localized TUM fr3_teddy worse: 0.96 and 2.4 cm
        // against 0.52 and 2.2 cm with keyframes every 10 and 20 frames.)
        let inv = 1.0 / o.scale_factor as f64;
        let first = o.features as f64 * (1.0 - inv) / (1.0 - inv.powi(o.levels as i32));
        let mut out = Features::default();
        let mut owed = 0;
        for (k, level) in self.levels.iter_mut().enumerate() {
            let share = if k + 1 == o.levels as usize {
                o.features.saturating_sub(out.keypoints.len())
            } else {
                (first * inv.powi(k as i32)).round() as usize + owed
            };
            let corners = detect(level, o.fast_threshold);
            let mut kept = select(corners, share, o.grid, (level.width, level.height));
            owed = share.saturating_sub(kept.len());
            if kept.is_empty() {
                continue;
            }
            let (sx, sy) = (
                image.width as f32 / level.width as f32,
                image.height as f32 / level.height as f32,
            );
            for c in &mut kept {
                c.level = k as u8;
                // Where the pixel's centre lies in the picture (the levels' sizes are rounded).
                c.at = ((c.x as f32 + 0.5) * sx - 0.5, (c.y as f32 + 0.5) * sy - 0.5);
            }
            blur(level);
            level.place_tests(&self.tests);
            describe_all(level, &self.patch, &kept, &mut out);
        }
        Ok(out)
    }

    fn build_pyramid(&mut self, image: Gray<'_>) {
        let o = self.options;
        self.levels.resize_with(o.levels as usize, Level::default);
        let l0 = &mut self.levels[0];
        l0.width = image.width;
        l0.height = image.height;
        l0.image.clear();
        l0.image.extend_from_slice(image.data);
        for k in 1..self.levels.len() {
            let scale = o.scale_factor.powi(k as i32) as f64;
            let w = (image.width as f64 / scale).round() as usize;
            let h = (image.height as f64 / scale).round() as usize;
            let (done, rest) = self.levels.split_at_mut(k);
            resize(&done[k - 1], &mut rest[0], w.max(1), h.max(1), true);
        }
    }
}

with_avx2!(
    resize,
    fn(src: &Level, dst: &mut Level, w: usize, h: usize, shuffles: bool),
    resize_rows
);

/// Bilinear resize of `src` into `dst` (pixel centres aligned), weights in 1/128ths: for each
/// output row the two source rows are blended down (whole rows: vector code), then sampled
/// across, 8 outputs per byte shuffle where the CPU has one.
#[inline(always)]
fn resize_rows(src: &Level, dst: &mut Level, w: usize, h: usize, shuffles: bool) {
    dst.width = w;
    dst.height = h;
    dst.image.resize(w * h, 0);
    let (sw, sh) = (src.width, src.height);
    // The first source index and the second's weight; the pair stays inside.
    let taps = |i: usize, f: f32, n: usize| -> (usize, u16) {
        let s = ((i as f32 + 0.5) * f - 0.5).clamp(0.0, (n - 1) as f32);
        let i0 = (s as usize).min(n.saturating_sub(2));
        let wt = (((s - i0 as f32) * 128.0).round() as u16).min(128);
        (i0, wt)
    };
    if sw < 2 || sh < 2 {
        dst.image.fill(src.image.first().copied().unwrap_or(0));
        return;
    }
    let cols: Vec<(u32, u16)> = (0..w)
        .map(|x| {
            let (x0, wx) = taps(x, sw as f32 / w as f32, sw);
            (x0 as u32, wx)
        })
        .collect();
    let blocks = shuffles.then(|| Shuffles::new(&cols)).flatten();
    // Padded so that every block's 16-byte load stays inside.
    let mut blended = vec![0u8; sw + 16];
    for y in 0..h {
        let (y0, wy) = taps(y, sh as f32 / h as f32, sh);
        let top = &src.image[y0 * sw..(y0 + 1) * sw];
        let bottom = &src.image[(y0 + 1) * sw..(y0 + 2) * sw];
        for ((d, &a), &b) in blended.iter_mut().zip(top).zip(bottom) {
            *d = ((a as u16 * (128 - wy) + b as u16 * wy + 64) >> 7) as u8;
        }
        let out = &mut dst.image[y * w..(y + 1) * w];
        let done = blocks.as_ref().map_or(0, |b| b.resample(&blended, out));
        for (d, &(x0, wx)) in out[done..].iter_mut().zip(&cols[done..]) {
            let pair = &blended[x0 as usize..x0 as usize + 2];
            *d = ((pair[0] as u16 * (128 - wx) + pair[1] as u16 * wx + 64) >> 7) as u8;
        }
    }
}

/// A horizontal resample's taps in blocks of 8 outputs, for SSSE3's byte shuffle: per block,
/// where its 16 source bytes start, which of them each output's two taps are (as 16-bit lanes:
/// the high byte's index 0x80 reads as zero) and their weights. Same arithmetic as the scalar
/// loop, so the pyramid does not depend on the CPU.
struct Shuffles(Vec<Shuffle>);

#[derive(Clone, Copy)]
struct Shuffle {
    start: u32,
    left: [u8; 16],
    right: [u8; 16],
    weight_left: [u16; 8],
    weight_right: [u16; 8],
}

impl Shuffles {
    /// None where the CPU has no byte shuffle, or some block's taps span over 16 bytes (a
    /// downscale by more than about 2).
    fn new(cols: &[(u32, u16)]) -> Option<Shuffles> {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("ssse3") {
            let mut blocks = Vec::with_capacity(cols.len() / 8);
            for chunk in cols.chunks_exact(8) {
                let start = chunk[0].0;
                let mut b = Shuffle {
                    start,
                    left: [0x80; 16],
                    right: [0x80; 16],
                    weight_left: [0; 8],
                    weight_right: [0; 8],
                };
                for (j, &(x0, wx)) in chunk.iter().enumerate() {
                    let at = x0 - start;
                    if at + 1 >= 16 {
                        return None;
                    }
                    b.left[2 * j] = at as u8;
                    b.right[2 * j] = at as u8 + 1;
                    b.weight_left[j] = 128 - wx;
                    b.weight_right[j] = wx;
                }
                blocks.push(b);
            }
            return Some(Shuffles(blocks));
        }
        let _ = cols;
        None
    }

    /// Writes the blocks' outputs of one row from `blended` (padded by 16 bytes) and returns how
    /// many were written.
    fn resample(&self, blended: &[u8], out: &mut [u8]) -> usize {
        #[cfg(target_arch = "x86_64")]
        {
            // SAFETY: `Shuffles::new` returned blocks only after finding SSSE3 on this CPU;
            // every load and store goes through a bounds-checked slice of its length.
            #[allow(unsafe_code)]
            unsafe {
                shuffle::resample(&self.0, blended, out)
            };
            self.0.len() * 8
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            let _ = (blended, out);
            0
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[allow(unsafe_code)]
mod shuffle {
    use super::Shuffle;
    use std::arch::x86_64::*;

    #[target_feature(enable = "ssse3")]
    pub(super) unsafe fn resample(blocks: &[Shuffle], blended: &[u8], out: &mut [u8]) {
        let round = _mm_set1_epi16(64);
        for (b, o) in blocks.iter().zip(out.chunks_exact_mut(8)) {
            let src = &blended[b.start as usize..b.start as usize + 16];
            let v = _mm_loadu_si128(src.as_ptr().cast());
            let left = _mm_shuffle_epi8(v, _mm_loadu_si128(b.left.as_ptr().cast()));
            let right = _mm_shuffle_epi8(v, _mm_loadu_si128(b.right.as_ptr().cast()));
            let sum = _mm_add_epi16(
                _mm_add_epi16(
                    _mm_mullo_epi16(left, _mm_loadu_si128(b.weight_left.as_ptr().cast())),
                    _mm_mullo_epi16(right, _mm_loadu_si128(b.weight_right.as_ptr().cast())),
                ),
                round,
            );
            let px = _mm_packus_epi16(_mm_srli_epi16(sum, 7), _mm_setzero_si128());
            _mm_storel_epi64(o.as_mut_ptr().cast(), px);
        }
    }
}

/// Bit i set where `flags[i]` is 1 (each is 0 or 1), eight at a time: the multiply gathers
/// byte j's low bit into bit 56 + j. (A loop of shifts and ors does not vectorize.)
#[inline(always)]
fn bitmask(flags: &[u8; LANES]) -> u32 {
    let mut bits = 0u32;
    for k in 0..LANES / 8 {
        let mut word = [0u8; 8];
        word.copy_from_slice(&flags[8 * k..8 * k + 8]);
        let gathered = u64::from_le_bytes(word).wrapping_mul(0x0102_0408_1020_4080) >> 56;
        bits |= (gathered as u32) << (8 * k);
    }
    bits
}

#[inline(always)]
fn load(image: &[u8], at: usize) -> [u8; LANES] {
    let mut a = [0u8; LANES];
    a.copy_from_slice(&image[at..at + LANES]);
    a
}

/// [`load`] without the bounds check, for the per-pixel loops that check their reach once per
/// level (the check per load was over a quarter of FAST's instructions).
///
/// # Safety
/// `at + LANES <= image.len()`.
#[inline(always)]
#[allow(unsafe_code)]
unsafe fn load_unchecked(image: &[u8], at: usize) -> [u8; LANES] {
    debug_assert!(at + LANES <= image.len());
    // SAFETY: the caller keeps the LANES bytes inside `image`; [u8; N] has no alignment.
    unsafe { std::ptr::read_unaligned(image.as_ptr().add(at).cast()) }
}

with_avx2!(
    fast_scores,
    fn(image: &[u8], score: &mut [u8], w: usize, threshold: u8),
    fast_rows
);
with_avx2!(
    local_maxima,
    fn(score: &[u8], w: usize, out: &mut Vec<Corner>),
    maxima_rows
);
with_avx2!(blur, fn(level: &mut Level), blur_rows);
with_avx2!(
    describe_all,
    fn(level: &Level, inside: &Patch, kept: &[Corner], out: &mut Features),
    describe_level
);

/// Orients and describes one level's kept corners into `out`.
#[inline(always)]
fn describe_level(level: &Level, inside: &Patch, kept: &[Corner], out: &mut Features) {
    for c in kept {
        let angle_deg = orientation(level, inside, c.x as usize, c.y as usize);
        let bin = ((angle_deg * ANGLE_BINS as f32 / 360.0).round() as usize) % ANGLE_BINS;
        out.descriptors.push(describe(
            level,
            &level.tests_at[bin],
            c.x as usize,
            c.y as usize,
        ));
        out.keypoints.push(Keypoint {
            x_px: c.at.0,
            y_px: c.at.1,
            angle_deg,
            octave: c.level,
        });
    }
}

/// The FAST score of the pixels at least [`EDGE`] from the border that pass FAST-9 at
/// `threshold` (the largest threshold at which each is still a corner), `LANES` at a time,
/// into `score`, which is 0 elsewhere.
#[inline(always)]
fn fast_rows(image: &[u8], score: &mut [u8], w: usize, threshold: u8) {
    let h = image.len() / w;
    let offsets: [isize; 16] = CIRCLE.map(|(dx, dy)| dy as isize * w as isize + dx as isize);
    let x_end = w - EDGE;
    assert!(EDGE > 3 && x_end >= EDGE + LANES && image.len() == w * h && score.len() == w * h);
    for y in EDGE..h - EDGE {
        let mut x = EDGE;
        let mut done = EDGE;
        while done < x_end {
            if x + LANES > x_end {
                x = x_end - LANES;
            }
            let at = y * w + x;
            let c = load(image, at);
            let (mut hi, mut lo) = ([0u8; LANES], [0u8; LANES]);
            for i in 0..LANES {
                (hi[i], lo[i]) = (
                    c[i].saturating_add(threshold),
                    c[i].saturating_sub(threshold),
                );
            }
            // SAFETY: the circle reaches 3 rows and 3 columns from a pixel at least EDGE (> 3)
            // from every border, and a row's last step ends EDGE before its end, so every load
            // stays inside `image`, whose size is asserted above.
            #[allow(unsafe_code)]
            let ring_at =
                |k: usize| unsafe { load_unchecked(image, (at as isize + offsets[k]) as usize) };
            // A 9-pixel arc of the 16 covers pixel 0 or 8, and pixel 4 or 12.
            let (p0, p4, p8, p12) = (ring_at(0), ring_at(4), ring_at(8), ring_at(12));
            let (mut any_brighter, mut any_darker) = (0u8, 0u8);
            for i in 0..LANES {
                let b = |p: [u8; LANES]| (p[i] > hi[i]) as u8;
                let d = |p: [u8; LANES]| (p[i] < lo[i]) as u8;
                let (b0, b4, b8, b12) = (b(p0), b(p4), b(p8), b(p12));
                let (d0, d4, d8, d12) = (d(p0), d(p4), d(p8), d(p12));
                any_brighter |= (b0 | b8) & (b4 | b12);
                any_darker |= (d0 | d8) & (d4 | d12);
            }
            if any_brighter | any_darker != 0 {
                let mut ring = [[0u8; LANES]; 16];
                for (k, r) in ring.iter_mut().enumerate() {
                    *r = ring_at(k);
                }
                // Only the sides some lane may be a corner on.
                let mut best = [0u8; LANES];
                let mut gap = [[0u8; LANES]; 16];
                if any_brighter != 0 {
                    for (g, r) in gap.iter_mut().zip(&ring) {
                        for i in 0..LANES {
                            g[i] = r[i].saturating_sub(c[i]);
                        }
                    }
                    best = arc_score(&gap);
                }
                if any_darker != 0 {
                    for (g, r) in gap.iter_mut().zip(&ring) {
                        for i in 0..LANES {
                            g[i] = c[i].saturating_sub(r[i]);
                        }
                    }
                    let d = arc_score(&gap);
                    for i in 0..LANES {
                        best[i] = best[i].max(d[i]);
                    }
                }
                let mut strength = [0u8; LANES];
                for i in 0..LANES {
                    strength[i] = if best[i] > threshold { best[i] - 1 } else { 0 };
                }
                // Lanes before `done` were scored by the previous (overlapping) step, alike.
                score[at..at + LANES].copy_from_slice(&strength);
            }
            done = x + LANES;
            x += LANES;
        }
    }
}

/// The pixels at least [`EDGE`] from the border whose score is above all 8 neighbours' (so
/// above 0), as corners with their place and score, row by row, `LANES` at a time.
#[inline(always)]
fn maxima_rows(score: &[u8], w: usize, out: &mut Vec<Corner>) {
    let h = score.len() / w;
    let x_end = w - EDGE;
    assert!(EDGE > 1 && x_end >= EDGE + LANES && score.len() == w * h);
    for y in EDGE..h - EDGE {
        let rows = [
            &score[(y - 1) * w..y * w],
            &score[y * w..(y + 1) * w],
            &score[(y + 1) * w..(y + 2) * w],
        ];
        let mut x = EDGE;
        let mut done = EDGE;
        while done < x_end {
            if x + LANES > x_end {
                x = x_end - LANES;
            }
            // SAFETY: rows are `w` long and the loads reach from `x - 1 >= EDGE - 1` to
            // `x + 1 + LANES <= x_end + 1 < w` (asserted above).
            #[allow(unsafe_code)]
            let at = |r: &[u8], x: usize| unsafe { load_unchecked(r, x) };
            let c = at(rows[1], x);
            // Branch-free: about half the steps hold a corner, too many to predict.
            let mut m = at(rows[1], x - 1);
            let right = at(rows[1], x + 1);
            for r in [rows[0], rows[2]] {
                let (a, b, d) = (at(r, x - 1), at(r, x), at(r, x + 1));
                for i in 0..LANES {
                    m[i] = m[i].max(a[i]).max(b[i]).max(d[i]);
                }
            }
            let mut maximum = [0u8; LANES];
            for i in 0..LANES {
                maximum[i] = (c[i] > m[i].max(right[i])) as u8;
            }
            let mut bits = bitmask(&maximum);
            // Lanes before `done` were found by the previous (overlapping) step.
            bits &= u32::MAX << (done - x);
            while bits != 0 {
                let lane = bits.trailing_zeros() as usize;
                let cx = x + lane;
                out.push(Corner {
                    x: cx as u16,
                    y: y as u16,
                    level: 0,
                    at: (cx as f32, y as f32),
                    rank: c[lane],
                });
                bits &= bits - 1;
            }
            done = x + LANES;
            x += LANES;
        }
    }
}

/// FAST-9 corners at least [`EDGE`] from the level's border, after 3x3 non-maximum
/// suppression on the FAST score.
fn detect(level: &mut Level, threshold: u8) -> Vec<Corner> {
    let (w, h) = (level.width, level.height);
    if w < 2 * EDGE + LANES || h < 2 * EDGE + 1 {
        return Vec::new();
    }
    level.score.clear();
    level.score.resize(w * h, 0);
    fast_scores(&level.image, &mut level.score, w, threshold);
    let mut maxima = Vec::new();
    local_maxima(&level.score, w, &mut maxima);
    maxima
}

/// Per lane, the best over the 16 arcs of 9 of the arc's least difference. Arcs `j` and `j + 1`
/// share the 8 pixels `j + 1 ..= j + 8`, so the better of the two is
/// `min(min(those 8), max(d[j], d[j + 9]))`: 8 pairs, each from a minimum over 8 taken by
/// doubling (2, 4, 8) at odd starts only.
#[inline(always)]
fn arc_score(d: &[[u8; LANES]; 16]) -> [u8; LANES] {
    let mut m2 = [[0u8; LANES]; 8];
    let mut m4 = [[0u8; LANES]; 8];
    let mut best = [0u8; LANES];
    // m2[h] and m4[h] start at pixel 2h + 1.
    for (h, m) in m2.iter_mut().enumerate() {
        let k = 2 * h + 1;
        for i in 0..LANES {
            m[i] = d[k][i].min(d[(k + 1) % 16][i]);
        }
    }
    for h in 0..8 {
        for i in 0..LANES {
            m4[h][i] = m2[h][i].min(m2[(h + 1) % 8][i]);
        }
    }
    for h in 0..8 {
        let j = 2 * h;
        for i in 0..LANES {
            let m8 = m4[h][i].min(m4[(h + 2) % 8][i]);
            best[i] = best[i].max(m8.min(d[j][i].max(d[(j + 9) % 16][i])));
        }
    }
    best
}

/// Keeps `share` corners of a level by `rank`: each cell of the grid its part, strongest first; what
/// cells lack goes to the strongest of the rest, wherever they are.
fn select(
    mut corners: Vec<Corner>,
    share: usize,
    (gx, gy): (usize, usize),
    (w, h): (usize, usize),
) -> Vec<Corner> {
    if corners.len() <= share {
        return corners;
    }
    let strongest = |a: &Corner, b: &Corner| b.rank.cmp(&a.rank);
    if gx * gy == 1 {
        corners.select_nth_unstable_by(share, strongest);
        corners.truncate(share);
        return corners;
    }
    // The corners grouped by cell, each cell's in their order (a counting sort: no division
    // per corner, one buffer).
    let column_cell: Vec<u32> = (0..w).map(|x| (x * gx / w).min(gx - 1) as u32).collect();
    let row_cell: Vec<u32> = (0..h)
        .map(|y| ((y * gy / h).min(gy - 1) * gx) as u32)
        .collect();
    let cell_of = |c: &Corner| (row_cell[c.y as usize] + column_cell[c.x as usize]) as usize;
    let mut starts = vec![0usize; gx * gy + 1];
    for c in &corners {
        starts[cell_of(c) + 1] += 1;
    }
    for k in 1..starts.len() {
        starts[k] += starts[k - 1];
    }
    let mut grouped = corners.clone();
    let mut next = starts.clone();
    for c in &corners {
        let k = cell_of(c);
        grouped[next[k]] = *c;
        next[k] += 1;
    }
    let per_cell = share.div_ceil(gx * gy);
    let mut kept = Vec::with_capacity(share);
    let mut rest = Vec::new();
    for k in 0..gx * gy {
        let cell = &mut grouped[starts[k]..starts[k + 1]];
        if cell.len() > per_cell {
            cell.select_nth_unstable_by(per_cell, strongest);
            rest.extend_from_slice(&cell[per_cell..]);
            kept.extend_from_slice(&cell[..per_cell]);
        } else {
            kept.extend_from_slice(cell);
        }
    }
    if kept.len() > share {
        kept.select_nth_unstable_by(share, strongest);
        kept.truncate(share);
    } else {
        let room = share - kept.len();
        if rest.len() > room {
            rest.select_nth_unstable_by(room, strongest);
            rest.truncate(room);
        }
        kept.extend(rest);
    }
    kept
}

/// The separable 7x7 Gaussian of the level into `blurred` (its 3-pixel border is left as is:
/// no test point reaches it).
#[inline(always)]
fn blur_rows(level: &mut Level) {
    let (w, h) = (level.width, level.height);
    // Neither buffer's outer 3 pixels are written or read.
    level.scratch.resize(w * h, 0);
    level.blurred.resize(w * h, 0);
    for y in 0..h {
        let row = &level.image[y * w..(y + 1) * w];
        let out = &mut level.scratch[y * w + 3..(y + 1) * w - 3];
        for (x, o) in out.iter_mut().enumerate() {
            let p = |k: usize| row[x + k] as u16;
            *o = (symmetric(p(0) + p(6), p(1) + p(5), p(2) + p(4), p(3)) >> 8) as u8;
        }
    }
    for y in 3..h - 3 {
        let rows: [&[u8]; 7] =
            std::array::from_fn(|k| &level.scratch[(y + k - 3) * w..(y + k - 2) * w]);
        let out = &mut level.blurred[y * w..(y + 1) * w];
        for (x, o) in out.iter_mut().enumerate() {
            let p = |k: usize| rows[k][x] as u16;
            *o = (symmetric(p(0) + p(6), p(1) + p(5), p(2) + p(4), p(3)) >> 8) as u8;
        }
    }
}

/// The 7 taps of [`BLUR`] from the sums of the pixel pairs it weighs alike, rounded: 4
/// multiplications rather than 7 (the kernel is symmetric), to the same sum.
#[inline(always)]
fn symmetric(outer: u16, far: u16, near: u16, centre: u16) -> u16 {
    128 + outer * BLUR[0] + far * BLUR[1] + near * BLUR[2] + centre * BLUR[3]
}

/// The direction from the keypoint to its patch's intensity centroid, degrees in [0, 360).
/// The moments come from the masked patch's column and row sums (`m10 = sum u * column(u)`,
/// `m01 = sum v * row(v)`): per row one 32-pixel load, a mask and two additions (vector code).
#[inline(always)]
fn orientation(level: &Level, inside: &Patch, x: usize, y: usize) -> f32 {
    let w = level.width;
    let mut columns = [0u16; 32];
    // Rows above and below the centre, each weighed by its distance (at most 120 * 255 a
    // column: no overflow), so that no row needs a horizontal sum of its own.
    let (mut above, mut below) = ([0u16; 32], [0u16; 32]);
    for (r, mask) in inside.0.iter().enumerate() {
        let start = (y + r - HALF_PATCH as usize) * w + x - HALF_PATCH as usize;
        let row = &level.image[start..start + 32];
        let v = r as i32 - HALF_PATCH;
        let (weighted, distance) = if v < 0 {
            (&mut above, (-v) as u16)
        } else {
            (&mut below, v as u16)
        };
        for i in 0..32 {
            let p = (row[i] & mask[i]) as u16;
            columns[i] += p;
            weighted[i] += p * distance;
        }
    }
    let m01: i32 = (0..32).map(|i| below[i] as i32 - above[i] as i32).sum();
    let m10: i32 = (0..32)
        .map(|i| (i as i32 - HALF_PATCH) * columns[i] as i32)
        .sum();
    let a = (m01 as f32).atan2(m10 as f32).to_degrees();
    if a < 0.0 {
        a + 360.0
    } else if a >= 360.0 {
        0.0
    } else {
        a
    }
}

/// The circular patch of radius [`HALF_PATCH`] as byte masks: per row (top to bottom) and
/// pixel (left to right, the 32nd always outside), 0xff inside.
struct Patch([[u8; 32]; 2 * HALF_PATCH as usize + 1]);

impl Patch {
    fn new() -> Patch {
        let mut m = [[0; 32]; 2 * HALF_PATCH as usize + 1];
        for (r, row) in m.iter_mut().enumerate() {
            let v = r as i32 - HALF_PATCH;
            let reach = ((HALF_PATCH * HALF_PATCH - v * v) as f32).sqrt().round() as i32;
            for (i, b) in row.iter_mut().enumerate().take(2 * HALF_PATCH as usize + 1) {
                if (i as i32 - HALF_PATCH).abs() <= reach {
                    *b = 0xff;
                }
            }
        }
        Patch(m)
    }
}

/// The 256 tests of one keypoint on the blurred level: bit set where the first point is darker.
#[inline(always)]
fn describe(level: &Level, tests: &[[i32; 2]; 256], x: usize, y: usize) -> Descriptor {
    let img = &level.blurred;
    // The tests' offsets were made for this level's width.
    assert!(
        level.tests_width == level.width
            && x >= EDGE
            && y >= EDGE
            && x + EDGE <= level.width
            && (y + EDGE) * level.width <= img.len()
    );
    let centre = (y * level.width + x) as isize;
    let at = |offset: i32| {
        let i = (centre + offset as isize) as usize;
        debug_assert!(i < img.len());
        // SAFETY: every test point lies within TEST_RADIUS (< EDGE) of the keypoint, which is
        // at least EDGE from each border (asserted above), so `i` indexes inside the level.
        #[allow(unsafe_code)]
        unsafe {
            *img.get_unchecked(i)
        }
    };
    let mut d = [0u8; 32];
    for (byte, chunk) in d.iter_mut().zip(tests.chunks_exact(8)) {
        let mut b = 0u8;
        for (bit, t) in chunk.iter().enumerate() {
            b |= ((at(t[0]) < at(t[1])) as u8) << bit;
        }
        *byte = b;
    }
    d
}

/// BRIEF's sampling (Calonder et al., "G II"): both points of each test drawn from an
/// isotropic Gaussian of a fifth of the patch width, kept inside [`TEST_RADIUS`]; a fixed seed,
/// so every map and every query agree.
fn test_pattern() -> Vec<[f32; 4]> {
    let mut state = 0x9e37_79b9_7f4a_7c15u64;
    let mut uniform = move || {
        state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    };
    let sigma = 31.0 / 5.0;
    let mut point = || loop {
        let (u1, u2) = (uniform().max(1e-12), uniform());
        let r = (-2.0 * u1.ln()).sqrt() * sigma;
        let (s, c) = (2.0 * std::f64::consts::PI * u2).sin_cos();
        let (x, y) = ((r * c).round() as f32, (r * s).round() as f32);
        if x * x + y * y <= TEST_RADIUS * TEST_RADIUS {
            return (x, y);
        }
    };
    let mut tests = Vec::with_capacity(256);
    while tests.len() < 256 {
        let (a, b) = (point(), point());
        if a != b {
            tests.push([a.0, a.1, b.0, b.1]);
        }
    }
    tests
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Blocks of 3x3 random gray: corners everywhere, at every strength.
    fn noise(w: usize, h: usize, seed: u32) -> Vec<u8> {
        crate::tests::blocks(w, h, 3, seed)
    }

    fn level(image: Vec<u8>, width: usize) -> Level {
        Level {
            width,
            height: image.len() / width,
            image,
            ..Default::default()
        }
    }

    /// FAST-9 straight from its definition: the largest t with 9 contiguous circle pixels all
    /// brighter than c + t (or all darker than c - t); none when that t is below `threshold`.
    fn fast_by_definition(img: &[u8], w: usize, x: usize, y: usize, threshold: u8) -> u8 {
        let c = img[y * w + x] as i32;
        let ring: Vec<i32> = CIRCLE
            .iter()
            .map(|&(dx, dy)| img[(y as i32 + dy) as usize * w + (x as i32 + dx) as usize] as i32)
            .collect();
        let mut best = 0;
        for t in 0..=255 {
            let arc =
                |f: &dyn Fn(i32) -> bool| (0..16).any(|k| (0..9).all(|j| f(ring[(k + j) % 16])));
            if arc(&|p| p > c + t) || arc(&|p| p < c - t) {
                best = t;
            } else {
                break;
            }
        }
        if best < threshold as i32 {
            0
        } else {
            best as u8
        }
    }

    #[test]
    fn fast_scores_exactly_the_corners_of_its_definition_and_keeps_their_local_maxima() {
        let (w, h) = (97, 60);
        for seed in [1, 2, 3] {
            let img = noise(w, h, seed);
            let mut score = vec![0u8; w * h];
            fast_scores(&img, &mut score, w, 20);
            let mut expected = vec![0u8; w * h];
            for y in EDGE..h - EDGE {
                for x in EDGE..w - EDGE {
                    // Ours is the largest t at which the pixel still passes, i.e. its
                    // defining t; the strict inequality makes it one less than the least gap.
                    expected[y * w + x] = fast_by_definition(&img, w, x, y, 20);
                }
            }
            assert!(expected.iter().filter(|&&s| s > 0).count() > 50);
            assert_eq!(score, expected);
            // The baseline build of the same loops agrees with whatever the CPU dispatched to.
            let mut plain = vec![0u8; w * h];
            fast_rows(&img, &mut plain, w, 20);
            assert_eq!(plain, score);
            let mut maxima = Vec::new();
            local_maxima(&score, w, &mut maxima);
            let strict: Vec<usize> = (EDGE..h - EDGE)
                .flat_map(|y| (EDGE..w - EDGE).map(move |x| y * w + x))
                .filter(|&at| {
                    let v = score[at];
                    v > 0
                        && [-1isize, 0, 1].iter().all(|&dy| {
                            [-1isize, 0, 1].iter().all(|&dx| {
                                (dx, dy) == (0, 0)
                                    || score[(at as isize + dy * w as isize + dx) as usize] < v
                            })
                        })
                })
                .collect();
            assert!(strict.len() > 20, "{}", strict.len());
            let at = |cs: &[Corner]| -> Vec<usize> {
                cs.iter()
                    .inspect(|c| assert_eq!(c.rank, score[c.y as usize * w + c.x as usize]))
                    .map(|c| c.y as usize * w + c.x as usize)
                    .collect()
            };
            assert_eq!(at(&maxima), strict);
            let mut plain = Vec::new();
            maxima_rows(&score, w, &mut plain);
            assert_eq!(at(&plain), strict);
        }
    }

    #[test]
    fn resize_is_the_same_with_and_without_shuffles() {
        let src = level(noise(203, 77, 4), 203);
        // From barely smaller to halved, and a third, which falls back to the scalar loop.
        for w in [200, 170, 169, 120, 101, 68] {
            let (mut a, mut b) = (Level::default(), Level::default());
            resize(&src, &mut a, w, 60, true);
            resize_rows(&src, &mut b, w, 60, false);
            assert_eq!(a.image, b.image, "width {w}");
        }
        let cols: Vec<(u32, u16)> = (0..100).map(|x| (x * 5 / 2, 64)).collect();
        assert!(
            Shuffles::new(&cols).is_none(),
            "8 outputs at 2.5x span 19 bytes"
        );
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("ssse3") {
            let cols: Vec<(u32, u16)> = (0..100).map(|x| (x * 6 / 5, 64)).collect();
            assert_eq!(Shuffles::new(&cols).map(|s| s.0.len()), Some(12));
        }
    }

    #[test]
    fn blur_is_the_same_on_every_path_and_keeps_flat_gray_flat() {
        let (w, h) = (80, 50);
        let mut a = level(noise(w, h, 9), w);
        let mut b = level(noise(w, h, 9), w);
        blur(&mut a);
        blur_rows(&mut b);
        assert_eq!(a.blurred, b.blurred);
        let mut flat = level(vec![77; w * h], w);
        blur(&mut flat);
        assert!(flat.blurred[3 * w + 3..(h - 3) * w - 3]
            .chunks(w)
            .all(|r| r[..w - 6].iter().all(|&v| v == 77)));
    }

    #[test]
    fn a_quarter_turn_keeps_keypoints_and_descriptors() {
        let (w, h) = (240, 240);
        let img = noise(w, h, 5);
        // Smooth the blocks a little so that corners are not all alike.
        let mut src = level(img, w);
        blur(&mut src);
        let img: Vec<u8> = src.blurred.clone();
        let turned: Vec<u8> = (0..w * h)
            .map(|i| {
                let (x, y) = (i % w, i / w);
                img[(w - 1 - x) * w + y] // (x, y) in the turned picture is (y, w-1-x) here
            })
            .collect();
        let mut orb = Orb::new(OrbOptions {
            features: 500,
            ..Default::default()
        })
        .unwrap();
        let gray = |data| Gray {
            width: w,
            height: h,
            data,
        };
        let a = orb.extract(gray(img.as_slice())).unwrap();
        let b = orb.extract(gray(turned.as_slice())).unwrap();
        let (mut same, mut oriented, mut close) = (0, 0, 0);
        for (ka, da) in a.keypoints.iter().zip(&a.descriptors) {
            // Where this keypoint lands in the turned picture.
            let (x, y) = (w as f32 - 1.0 - ka.y_px, ka.x_px);
            let hit = b.keypoints.iter().zip(&b.descriptors).find(|(kb, _)| {
                let reach = 1.2f32.powi(ka.octave as i32);
                kb.octave == ka.octave
                    && (kb.x_px - x).abs() <= reach
                    && (kb.y_px - y).abs() <= reach
            });
            if let Some((kb, db)) = hit {
                same += 1;
                let turn = (kb.angle_deg - ka.angle_deg).rem_euclid(360.0);
                // On this noise the centroid's direction wavers by some degrees; where it
                // turned with the picture, the steered tests must too.
                if (turn - 90.0).abs() < 5.0 {
                    oriented += 1;
                    close += (crate::hamming(da, db) <= 40) as usize;
                }
            }
        }
        assert!(
            same * 10 > a.keypoints.len() * 9,
            "{same} of {}",
            a.keypoints.len()
        );
        assert!(oriented * 2 > same, "{oriented} of {same}");
        assert!(close * 100 >= oriented * 98, "{close} of {oriented}");
    }
}
