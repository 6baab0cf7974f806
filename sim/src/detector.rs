//! Perception as a real robot has it: a detector model (boxes, class, score) and stereo depth noise,
//! in place of the renderer's ground-truth instance labels.
//!
//! **Detection probability** of an instance visible in a frame (per frame, independently drawn):
//! `p = p_max · f_dist(z) · f_area(a) · (1 − occlusion_weight · o)` where
//! - `z` is the mean depth of its visible pixels; `f_dist = 1` up to `near_m`, falling linearly to
//!   `p_far` at `far_m` and beyond (no valid depth: `far_m`);
//! - `a` its visible pixel area as a fraction of the image; `f_area = 0` below `min_area`, rising
//!   linearly to 1 at `full_area` (fractions, so 160 x 120 and 640 x 480 cameras behave alike);
//! - `o` the occluded fraction: `1 − visible / projected`, `projected` the area of the image
//!   rectangle bounding its 3D box's projected corners (0 when a corner is behind the camera).
//!
//! A detected instance may be **confused** with a similar category (`confusions`: `from`, `to`, `p`;
//! the first that fires wins); its box is the visible pixels' bounding box with each edge jittered
//! by up to `box_jitter` of the box size; its score is `min_score + (1 − min_score) · p · s`,
//! `s` uniform in [0.6, 1]. **False positives**: Poisson(`false_positives`) per frame, a label from
//! `false_positive_labels`, a random box 5–25 % of the image wide and 5–30 % high, a low score.
//! Door frames are detected only with `doorways = true` (no common detector has the class).
//!
//! **Stereo depth** (OAK-D-like): `σ = sigma_k · z²` Gaussian noise (stereo geometry:
//! `Δz = z² · Δd / (f · B)`; OAK-D Pro, 7.5 cm baseline, ~440 px focal at 640 px, 1/8 px subpixel
//! disparity: `k ≈ 0.004 /m`), and pixels on depth edges (a 4-neighbour more than `edge_jump · z`
//! away or without a reading) dropped with probability `edge_hole_p`. Depth leaving the camera's
//! range reads 0.
//!
//! Every draw is a hash of the frame seed and the instance or pixel: the same episode gives the same
//! detections, bit for bit, on any thread count.

use crate::categories::{self, DOORWAY};
use crate::config::{check, CameraSpec, SimConfigError};
use crate::house::House;
use crate::render::Frame;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Where the agent's semantics come from in an evaluation run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PerceptionMode {
    /// The suite decides: `detector` for `*-train` and `*-val`, `gt` for `*-mini` and `*-template`.
    #[default]
    Auto,
    /// Ground-truth instance labels (the oracle-perception ablation).
    Gt,
    /// The detector model below, through the robot's `detections` input.
    Detector,
}

impl PerceptionMode {
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "auto" => Some(Self::Auto),
            "gt" => Some(Self::Gt),
            "detector" => Some(Self::Detector),
            _ => None,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Self::Auto => "auto",
            Self::Gt => "gt",
            Self::Detector => "detector",
        }
    }
}

/// `[perception]` of the sim config.
#[derive(Debug, Clone, PartialEq, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct PerceptionSpec {
    pub mode: PerceptionMode,
    pub detector: DetectorSpec,
    pub depth: StereoDepthSpec,
}

/// One confusion: a detection of `from` is reported as `to` with probability `p`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Confusion {
    pub from: String,
    pub to: String,
    pub p: f32,
}

/// `[perception.detector]`: the detector model (module docs).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DetectorSpec {
    pub p_max: f32,
    pub near_m: f32,
    pub far_m: f32,
    pub p_far: f32,
    pub min_area: f32,
    pub full_area: f32,
    pub occlusion_weight: f32,
    pub false_positives: f32,
    pub false_positive_labels: Vec<String>,
    pub box_jitter: f32,
    pub min_score: f32,
    pub doorways: bool,
    pub confusions: Vec<Confusion>,
}

impl Default for DetectorSpec {
    fn default() -> Self {
        let c = |from: &str, to: &str, p: f32| Confusion {
            from: from.into(),
            to: to.into(),
            p,
        };
        Self {
            p_max: 0.9,
            near_m: 2.0,
            far_m: 5.0,
            p_far: 0.35,
            min_area: 0.0015,
            full_area: 0.02,
            occlusion_weight: 0.6,
            false_positives: 0.08,
            false_positive_labels: ["chair", "plant", "cabinet", "bottle", "cup", "book", "lamp"]
                .map(String::from)
                .to_vec(),
            box_jitter: 0.08,
            min_score: 0.3,
            doorways: false,
            confusions: vec![
                c("chair", "armchair", 0.08),
                c("chair", "stool", 0.05),
                c("armchair", "chair", 0.12),
                c("armchair", "sofa", 0.08),
                c("stool", "chair", 0.1),
                c("sofa", "bed", 0.06),
                c("sofa", "armchair", 0.06),
                c("bed", "sofa", 0.06),
                c("tv_monitor", "laptop", 0.08),
                c("laptop", "tv_monitor", 0.1),
                c("cabinet", "wardrobe", 0.08),
                c("wardrobe", "cabinet", 0.08),
                c("nightstand", "cabinet", 0.1),
                c("desk", "dining_table", 0.08),
                c("dining_table", "desk", 0.06),
                c("coffee_table", "dining_table", 0.08),
                c("cup", "bottle", 0.1),
                c("bottle", "cup", 0.08),
                c("oven", "microwave", 0.05),
                c("bookshelf", "cabinet", 0.06),
            ],
        }
    }
}

/// `[perception.depth]`: stereo depth noise (module docs).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StereoDepthSpec {
    pub sigma_k: f32,
    pub edge_hole_p: f32,
    pub edge_jump: f32,
}

impl Default for StereoDepthSpec {
    fn default() -> Self {
        Self {
            sigma_k: 0.004,
            edge_hole_p: 0.5,
            edge_jump: 0.1,
        }
    }
}

impl PerceptionSpec {
    /// Range checks; every error names `file` and the key.
    pub fn validate(&self, file: &Path) -> Result<(), SimConfigError> {
        let d = &self.detector;
        let unit =
            |key: &str, v: f32| check(file, &format!("perception.{key}"), v as f64, 0.0, 1.0);
        unit("detector.p_max", d.p_max)?;
        unit("detector.p_far", d.p_far)?;
        unit("detector.min_area", d.min_area)?;
        unit("detector.occlusion_weight", d.occlusion_weight)?;
        unit("detector.box_jitter", d.box_jitter)?;
        unit("detector.min_score", d.min_score)?;
        unit("depth.edge_hole_p", self.depth.edge_hole_p)?;
        check(
            file,
            "perception.detector.full_area",
            d.full_area as f64,
            d.min_area as f64,
            1.0,
        )?;
        check(
            file,
            "perception.detector.near_m",
            d.near_m as f64,
            0.0,
            100.0,
        )?;
        check(
            file,
            "perception.detector.far_m",
            d.far_m as f64,
            d.near_m as f64,
            100.0,
        )?;
        check(
            file,
            "perception.detector.false_positives",
            d.false_positives as f64,
            0.0,
            20.0,
        )?;
        check(
            file,
            "perception.depth.sigma_k",
            self.depth.sigma_k as f64,
            0.0,
            1.0,
        )?;
        check(
            file,
            "perception.depth.edge_jump",
            self.depth.edge_jump as f64,
            0.0,
            10.0,
        )?;
        let known = |key: String, name: &str| {
            if categories::index_of(name).is_some() {
                Ok(())
            } else {
                Err(SimConfigError::Invalid {
                    file: file.to_path_buf(),
                    key,
                    message: format!("unknown category `{name}`"),
                })
            }
        };
        for (i, l) in d.false_positive_labels.iter().enumerate() {
            known(format!("perception.detector.false_positive_labels[{i}]"), l)?;
        }
        for (i, c) in d.confusions.iter().enumerate() {
            known(format!("perception.detector.confusions[{i}].from"), &c.from)?;
            known(format!("perception.detector.confusions[{i}].to"), &c.to)?;
            unit(&format!("detector.confusions[{i}].p"), c.p)?;
        }
        Ok(())
    }
}

/// One detection, as a 2D detector reports it.
#[derive(Debug, Clone, PartialEq)]
pub struct BoxDetection {
    pub label: &'static str,
    pub score: f32,
    /// `[u0, v0, u1, v1)` in pixels.
    pub bbox: [u32; 4],
    /// The instance id it came from (0 for a false positive); for evaluation only.
    pub instance: u16,
}

#[derive(Debug, Clone, Copy, Default)]
struct InstanceStat {
    pixels: u32,
    depth_sum: f32,
    depth_n: u32,
    bbox: [u32; 4],
}

/// Uniform in [0, 1) from a seed and two salts.
fn unit(seed: u64, a: u64, b: u64) -> f32 {
    let h = crate::derive_seed(crate::derive_seed(seed, a), b);
    (h >> 40) as f32 / (1u64 << 24) as f32
}

/// The detector model with its scratch buffers (sized on first use, reused after).
pub struct Detector {
    spec: DetectorSpec,
    confusions: Vec<(usize, &'static str, f32)>,
    fp_labels: Vec<&'static str>,
    stats: Vec<InstanceStat>,
}

impl Detector {
    /// A detector for a validated spec (unknown category names are skipped).
    pub fn new(spec: &DetectorSpec) -> Self {
        let name = |n: &str| categories::index_of(n).map(|k| categories::CATEGORIES[k].name);
        Self {
            spec: spec.clone(),
            confusions: spec
                .confusions
                .iter()
                .filter_map(|c| Some((categories::index_of(&c.from)?, name(&c.to)?, c.p)))
                .collect(),
            fp_labels: spec
                .false_positive_labels
                .iter()
                .filter_map(|l| name(l))
                .collect(),
            stats: Vec::new(),
        }
    }

    /// The detections of `frame`, rendered at `pose` in `house`, into `out` (cleared first).
    pub fn detect(
        &mut self,
        frame: &Frame,
        house: &House,
        cam: &CameraSpec,
        pose: [f32; 3],
        seed: u64,
        out: &mut Vec<BoxDetection>,
    ) {
        out.clear();
        let (w, h) = (frame.width, frame.height);
        let n_obj = house.objects.len();
        self.stats.clear();
        self.stats
            .resize(n_obj + house.doors.len() + 1, InstanceStat::default());
        for v in 0..h {
            for u in 0..w {
                let i = v * w + u;
                let k = frame.instance[i] as usize;
                if k == 0 || k >= self.stats.len() {
                    continue;
                }
                let s = &mut self.stats[k];
                if s.pixels == 0 {
                    s.bbox = [u as u32, v as u32, u as u32 + 1, v as u32 + 1];
                } else {
                    s.bbox[0] = s.bbox[0].min(u as u32);
                    s.bbox[2] = s.bbox[2].max(u as u32 + 1);
                    s.bbox[3] = v as u32 + 1;
                }
                s.pixels += 1;
                let z = frame.depth[i];
                if z > 0.0 {
                    s.depth_sum += z;
                    s.depth_n += 1;
                }
            }
        }
        let sp = &self.spec;
        let image = (w * h) as f32;
        for k in 1..self.stats.len() {
            let s = self.stats[k];
            if s.pixels == 0 {
                continue;
            }
            let (label, occluded) = if k <= n_obj {
                let o = &house.objects[k - 1];
                let proj = projected_area(o.min, o.max, cam, pose, w, h);
                let occ = if proj > 0.0 {
                    (1.0 - s.pixels as f32 / proj).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                (categories::CATEGORIES[o.category].name, occ)
            } else if sp.doorways {
                (DOORWAY, 0.0)
            } else {
                continue;
            };
            let z = if s.depth_n > 0 {
                s.depth_sum / s.depth_n as f32
            } else {
                sp.far_m
            };
            let f_dist = if z <= sp.near_m {
                1.0
            } else if z >= sp.far_m {
                sp.p_far
            } else {
                1.0 - (1.0 - sp.p_far) * (z - sp.near_m) / (sp.far_m - sp.near_m).max(1e-6)
            };
            let a = s.pixels as f32 / image;
            let f_area = if a < sp.min_area {
                0.0
            } else if a >= sp.full_area {
                1.0
            } else {
                (a - sp.min_area) / (sp.full_area - sp.min_area).max(1e-9)
            };
            let p = sp.p_max * f_dist * f_area * (1.0 - sp.occlusion_weight * occluded);
            let k64 = k as u64;
            if unit(seed, k64, 1) >= p {
                continue;
            }
            let mut label = label;
            if k <= n_obj {
                let cat = house.objects[k - 1].category;
                for (j, &(from, to, pc)) in self.confusions.iter().enumerate() {
                    if from == cat && unit(seed, k64, 100 + j as u64) < pc {
                        label = to;
                        break;
                    }
                }
            }
            let score = sp.min_score + (1.0 - sp.min_score) * p * (0.6 + 0.4 * unit(seed, k64, 2));
            let bbox = jitter(s.bbox, sp.box_jitter, w, h, |j| unit(seed, k64, 10 + j));
            out.push(BoxDetection {
                label,
                score,
                bbox,
                instance: k as u16,
            });
        }
        // False positives: Poisson by inversion of its CDF.
        if self.fp_labels.is_empty() || sp.false_positives <= 0.0 {
            return;
        }
        let u = unit(seed, 0, 7);
        let (mut n, mut pk, mut cdf) = (0u64, (-sp.false_positives).exp(), 0.0f32);
        loop {
            cdf += pk;
            if u < cdf || n >= 20 {
                break;
            }
            n += 1;
            pk *= sp.false_positives / n as f32;
        }
        for j in 0..n {
            let r = |s: u64| unit(seed, 1_000 + j, s);
            let label = self.fp_labels
                [(r(0) * self.fp_labels.len() as f32) as usize % self.fp_labels.len()];
            let bw = ((0.05 + 0.2 * r(1)) * w as f32).max(1.0) as u32;
            let bh = ((0.05 + 0.25 * r(2)) * h as f32).max(1.0) as u32;
            let u0 = (r(3) * (w as u32 - bw.min(w as u32)) as f32) as u32;
            let v0 = (r(4) * (h as u32 - bh.min(h as u32)) as f32) as u32;
            out.push(BoxDetection {
                label,
                score: sp.min_score + 0.3 * (1.0 - sp.min_score) * r(5),
                bbox: [u0, v0, (u0 + bw).min(w as u32), (v0 + bh).min(h as u32)],
                instance: 0,
            });
        }
    }
}

/// Each edge of `b` moved by up to `jitter` of the box size; clipped, never empty.
fn jitter(b: [u32; 4], jitter: f32, w: usize, h: usize, r: impl Fn(u64) -> f32) -> [u32; 4] {
    let (bw, bh) = ((b[2] - b[0]) as f32, (b[3] - b[1]) as f32);
    let mv = |x: u32, size: f32, j: u64, hi: usize| {
        (x as f32 + (2.0 * r(j) - 1.0) * jitter * size)
            .round()
            .clamp(0.0, hi as f32) as u32
    };
    let (u0, v0) = (mv(b[0], bw, 0, w), mv(b[1], bh, 1, h));
    let (u1, v1) = (mv(b[2], bw, 2, w), mv(b[3], bh, 3, h));
    let (u0, u1) = if u1 > u0 { (u0, u1) } else { (b[0], b[2]) };
    let (v0, v1) = if v1 > v0 { (v0, v1) } else { (b[1], b[3]) };
    [u0, v0, u1, v1]
}

/// Pixel area of the image rectangle bounding the projection of the box `[min, max]`, clipped to
/// the image; 0 when a corner is behind the camera (the renderer's pinhole, see `render`).
fn projected_area(
    min: [f32; 3],
    max: [f32; 3],
    cam: &CameraSpec,
    pose: [f32; 3],
    w: usize,
    h: usize,
) -> f32 {
    let f = cam.focal();
    let (cx, cy) = (w as f32 / 2.0, h as f32 / 2.0);
    let (c, s) = (pose[2].cos(), pose[2].sin());
    let (mut u0, mut v0, mut u1, mut v1) = (f32::MAX, f32::MAX, f32::MIN, f32::MIN);
    for k in 0..8 {
        let p = [
            if k & 1 == 0 { min[0] } else { max[0] },
            if k & 2 == 0 { min[1] } else { max[1] },
            if k & 4 == 0 { min[2] } else { max[2] },
        ];
        let d = [p[0] - pose[0], p[1] - pose[1], p[2] - cam.height_m];
        let z = d[0] * c + d[1] * s;
        if z < 0.05 {
            return 0.0;
        }
        let left = -d[0] * s + d[1] * c;
        let u = cx - f * left / z;
        let v = cy - f * d[2] / z;
        u0 = u0.min(u);
        u1 = u1.max(u);
        v0 = v0.min(v);
        v1 = v1.max(v);
    }
    let (u0, u1) = (u0.clamp(0.0, w as f32), u1.clamp(0.0, w as f32));
    let (v0, v1) = (v0.clamp(0.0, h as f32), v1.clamp(0.0, h as f32));
    (u1 - u0) * (v1 - v0)
}

/// Applies stereo depth noise to `depth` (`w x h`, metres, 0 = no reading) in place; `holes` is
/// scratch.
pub fn stereo_depth(
    depth: &mut [f32],
    w: usize,
    h: usize,
    spec: &StereoDepthSpec,
    cam: &CameraSpec,
    seed: u64,
    holes: &mut Vec<bool>,
) {
    holes.clear();
    holes.resize(depth.len(), false);
    if spec.edge_hole_p > 0.0 {
        for v in 0..h {
            for u in 0..w {
                let i = v * w + u;
                let z = depth[i];
                if z <= 0.0 {
                    continue;
                }
                let edge = [
                    (u > 0, i.wrapping_sub(1)),
                    (u + 1 < w, i + 1),
                    (v > 0, i.wrapping_sub(w)),
                    (v + 1 < h, i + w),
                ]
                .iter()
                .any(|&(ok, j)| {
                    ok && (depth[j] <= 0.0 || (depth[j] - z).abs() > spec.edge_jump * z)
                });
                holes[i] = edge && unit(seed, i as u64, 3) < spec.edge_hole_p;
            }
        }
    }
    for (i, d) in depth.iter_mut().enumerate() {
        if *d <= 0.0 {
            continue;
        }
        if holes[i] {
            *d = 0.0;
            continue;
        }
        if spec.sigma_k > 0.0 {
            // Box–Muller from two hashed uniforms.
            let u1 = unit(seed, i as u64, 4).max(1e-7);
            let u2 = unit(seed, i as u64, 5);
            let g = (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos();
            let z = *d + g * spec.sigma_k * *d * *d;
            *d = if z >= cam.depth_min_m && z <= cam.depth_max_m {
                z
            } else {
                0.0
            };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::render;
    use crate::scene::Scene;
    use crate::SimConfig;

    /// A frame of house 3 from its living room, with ground truth.
    fn view() -> (SimConfig, House, Frame, [f32; 3]) {
        let mut cfg = SimConfig::default();
        cfg.camera.width = 160;
        cfg.camera.height = 120;
        let house = House::generate(3, &cfg.house, cfg.robot.radius_m);
        let scene = Scene::new(&house);
        let mut best = (0, Frame::new(160, 120), [0.0; 3]);
        // The pose (of a few) that sees the most distinct objects.
        for room in &house.rooms {
            let [x, y] = room.center();
            let Some(i) = house.nav.nearest_free(x, y, 2.0) else {
                continue;
            };
            let (r, c) = house.grid.cell(i);
            let [x, y] = house.grid.center(r, c);
            for k in 0..4 {
                let pose = [x, y, k as f32 * std::f32::consts::FRAC_PI_2];
                let mut f = Frame::new(160, 120);
                render(&scene, &house, &cfg.camera, pose, 0, &mut f);
                let mut ids: Vec<u16> = f.instance.iter().copied().filter(|&k| k > 0).collect();
                ids.sort();
                ids.dedup();
                if ids.len() > best.0 {
                    best = (ids.len(), f, pose);
                }
            }
        }
        (cfg, house, best.1, best.2)
    }

    #[test]
    fn detections_are_deterministic_boxes_of_visible_objects() {
        let (cfg, house, frame, pose) = view();
        let mut det = Detector::new(&cfg.perception.detector);
        let (mut a, mut b) = (Vec::new(), Vec::new());
        det.detect(&frame, &house, &cfg.camera, pose, 11, &mut a);
        det.detect(&frame, &house, &cfg.camera, pose, 11, &mut b);
        assert_eq!(a, b);
        let mut seen = 0;
        for seed in 0..40 {
            det.detect(&frame, &house, &cfg.camera, pose, seed, &mut a);
            for d in &a {
                assert!(
                    d.bbox[0] < d.bbox[2]
                        && d.bbox[2] <= 160
                        && d.bbox[1] < d.bbox[3]
                        && d.bbox[3] <= 120
                );
                assert!(
                    (cfg.perception.detector.min_score..=1.0).contains(&d.score),
                    "{d:?}"
                );
                assert_ne!(d.label, DOORWAY, "no doorway class by default");
                if d.instance > 0 {
                    seen += 1;
                    let truth = house.objects[d.instance as usize - 1].name();
                    let confusable = cfg
                        .perception
                        .detector
                        .confusions
                        .iter()
                        .any(|c| c.from == truth && c.to == d.label);
                    assert!(
                        d.label == truth || confusable,
                        "{truth} reported as {}",
                        d.label
                    );
                }
            }
        }
        assert!(seen > 20, "{seen} true detections in 40 frames");
    }

    #[test]
    fn probability_falls_with_area_and_misses_happen() {
        let (cfg, house, frame, pose) = view();
        let mut spec = cfg.perception.detector.clone();
        spec.false_positives = 0.0;
        spec.confusions.clear();
        let count = |spec: &DetectorSpec| {
            let mut det = Detector::new(spec);
            let mut out = Vec::new();
            (0..200)
                .map(|s| {
                    det.detect(&frame, &house, &cfg.camera, pose, s, &mut out);
                    out.len()
                })
                .sum::<usize>()
        };
        let base = count(&spec);
        let mut perfect = spec.clone();
        (
            perfect.p_max,
            perfect.p_far,
            perfect.occlusion_weight,
            perfect.min_area,
            perfect.full_area,
        ) = (1.0, 1.0, 0.0, 0.0, 0.0);
        let all = count(&perfect);
        assert!(base < all, "misses: {base} of {all}");
        let mut strict = spec.clone();
        strict.min_area = 0.05;
        strict.full_area = 0.2;
        assert!(count(&strict) < base);
        let mut fp = spec.clone();
        fp.false_positives = 2.0;
        fp.p_max = 0.0;
        let n = count(&fp);
        assert!(
            (300..=500).contains(&n),
            "Poisson(2) over 200 frames gave {n}"
        );
    }

    #[test]
    fn stereo_depth_is_noisy_with_holes_at_edges() {
        let (cfg, _, frame, _) = view();
        let mut d = frame.depth.clone();
        let mut holes = Vec::new();
        let spec = StereoDepthSpec::default();
        stereo_depth(&mut d, 160, 120, &spec, &cfg.camera, 5, &mut holes);
        let mut again = frame.depth.clone();
        stereo_depth(&mut again, 160, 120, &spec, &cfg.camera, 5, &mut holes);
        assert_eq!(d, again);
        let (mut changed, mut lost, mut err2) = (0, 0, 0.0f64);
        for (a, b) in frame.depth.iter().zip(&d) {
            if *a > 0.0 && *b == 0.0 {
                lost += 1;
            } else if *a > 0.0 {
                changed += (a != b) as usize;
                err2 += ((b - a) / (a * a)).powi(2) as f64;
            }
        }
        assert!(lost > 0 && changed > 1000, "lost {lost}, changed {changed}");
        let rel = (err2 / changed as f64).sqrt();
        assert!(
            (rel - spec.sigma_k as f64).abs() < 0.3 * spec.sigma_k as f64,
            "{rel}"
        );
    }

    #[test]
    fn bad_probabilities_name_the_key() {
        let base = crate::config::EMBEDDED_SIM_TOML;
        for (from, to, key) in [
            ("p_max = 0.9", "p_max = 1.5", "perception.detector.p_max"),
            (
                "edge_hole_p = 0.5",
                "edge_hole_p = -0.1",
                "perception.depth.edge_hole_p",
            ),
            (
                "p = 0.08 }",
                "p = 2.0 }",
                "perception.detector.confusions[0].p",
            ),
            (
                "to = \"armchair\", p = 0.08",
                "to = \"throne\", p = 0.08",
                "perception.detector.confusions[0].to",
            ),
        ] {
            assert!(base.contains(from), "{from}");
            let text = base.replacen(from, to, 1);
            let e = SimConfig::from_str(&text, Path::new("x.toml"))
                .unwrap_err()
                .to_string();
            assert!(e.contains(key) && e.contains("x.toml"), "{e}");
        }
        let c = SimConfig::default();
        assert_eq!(c.perception, PerceptionSpec::default());
        assert_eq!(c.hard_house, crate::config::HouseSpec::hard());
    }
}
