//! YOLOv8 detection networks (any scale: n, s, m, l, x) on candle, from a safetensors file of the
//! PyTorch model's `state_dict` as Ultralytics names it (`model.0.conv.weight`, `model.0.bn.*`,
//! … `model.22.cv3.2.2.bias`). Export one with
//!
//! ```python
//! from ultralytics import YOLO; from safetensors.torch import save_file
//! sd = YOLO("yolov8n.pt").model.state_dict()
//! save_file({k: v.float().contiguous() for k, v in sd.items()}, "yolov8n.safetensors")
//! ```
//!
//! The scale is read from the tensors' shapes (channels of every layer, bottlenecks per C2f from
//! the keys present, classes from the head), so no architecture file is needed. Batch norms are
//! folded into their convolutions at load (`w·γ/√(σ²+ε)`, `β − μ·γ/√(σ²+ε)`, ε = 10⁻³ as
//! Ultralytics trains them); a checkpoint already fused (convolutions with a bias) loads as is.
//!
//! The graph (Ultralytics' `yolov8.yaml`): a backbone of stride-2 convolutions and C2f blocks to
//! strides 8, 16 and 32, SPPF, a PAN neck (nearest 2× upsampling, concatenation, C2f; then
//! stride-2 convolutions back down), and the decoupled head per stride: two 3×3 convolutions and a
//! 1×1 to `4·16` box bins (`cv2`), the same to one logit per class (`cv3`).

use super::decode::{decode_head, nms, Detection, REG_MAX};
use super::letterbox::letterbox;
use super::DetectError;
use candle_core::{Device, Tensor};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// How the detector runs.
#[derive(Debug, Clone, PartialEq)]
pub struct YoloConfig {
    /// The safetensors file.
    pub weights: PathBuf,
    /// Network input side (pixels, a multiple of 32): 320 is ~4× faster than 640.
    pub input: usize,
    /// Minimum class score.
    pub conf: f32,
    /// NMS IoU threshold.
    pub iou: f32,
    pub max_det: usize,
}

impl Default for YoloConfig {
    fn default() -> Self {
        Self {
            weights: PathBuf::new(),
            input: 320,
            conf: 0.25,
            iou: 0.45,
            max_det: 100,
        }
    }
}

/// Ultralytics' BatchNorm2d epsilon.
const BN_EPS: f64 = 1e-3;

/// A convolution with its batch norm folded in, then SiLU (`act`) or not (the head's last).
struct Conv {
    w: Tensor,
    b: Tensor,
    stride: usize,
    pad: usize,
    act: bool,
}

impl Conv {
    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let y = x
            .conv2d(&self.w, self.pad, self.stride, 1, 1)?
            .broadcast_add(&self.b)?;
        if self.act {
            candle_nn::ops::silu(&y)
        } else {
            Ok(y)
        }
    }
}

struct Bottleneck {
    cv1: Conv,
    cv2: Conv,
    add: bool,
}

/// C2f: split `cv1`'s output in two, run the bottlenecks on the second half one after another,
/// concatenate every intermediate, `cv2`.
struct C2f {
    cv1: Conv,
    cv2: Conv,
    m: Vec<Bottleneck>,
}

impl C2f {
    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let y = self.cv1.forward(x)?;
        let c = y.dim(1)? / 2;
        let mut ys = vec![y.narrow(1, 0, c)?, y.narrow(1, c, c)?];
        for b in &self.m {
            let last = ys.last().expect("two halves");
            let mut z = b.cv2.forward(&b.cv1.forward(last)?)?;
            if b.add {
                z = (z + last)?;
            }
            ys.push(z);
        }
        self.cv2.forward(&Tensor::cat(&ys, 1)?)
    }
}

/// SPPF: `cv1`, three chained 5×5 max pools (stride 1), concatenated with their input, `cv2`.
struct Sppf {
    cv1: Conv,
    cv2: Conv,
}

/// 5×5, stride 1, "same" max pool. Edge-replicating padding gives the max over the window's
/// in-image pixels, as PyTorch's −∞ padding does: the copies are of pixels already in the window.
fn max_pool5(x: &Tensor) -> candle_core::Result<Tensor> {
    x.pad_with_same(2, 2, 2)?
        .pad_with_same(3, 2, 2)?
        .max_pool2d_with_stride(5, 1)
}

impl Sppf {
    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let x = self.cv1.forward(x)?;
        let y1 = max_pool5(&x)?;
        let y2 = max_pool5(&y1)?;
        let y3 = max_pool5(&y2)?;
        self.cv2.forward(&Tensor::cat(&[x, y1, y2, y3], 1)?)
    }
}

/// One stride's head: box bins and class logits.
struct HeadLevel {
    reg: [Conv; 3],
    cls: [Conv; 3],
}

/// The network.
pub struct YoloV8 {
    convs: HashMap<usize, Conv>,
    c2f: HashMap<usize, C2f>,
    sppf: Sppf,
    head: Vec<HeadLevel>,
    pub classes: usize,
}

/// Layers that are plain stride-2 convolutions in `yolov8.yaml`.
const DOWN: [usize; 7] = [0, 1, 3, 5, 7, 16, 19];
/// C2f layers, and whether their bottlenecks add their input (backbone) or not (neck).
const C2F: [(usize, bool); 8] = [
    (2, true),
    (4, true),
    (6, true),
    (8, true),
    (12, false),
    (15, false),
    (18, false),
    (21, false),
];

struct Weights<'a> {
    t: &'a HashMap<String, Tensor>,
    file: &'a Path,
}

impl Weights<'_> {
    fn get(&self, k: &str) -> Result<&Tensor, DetectError> {
        self.t.get(k).ok_or_else(|| DetectError::Weights {
            file: self.file.display().to_string(),
            detail: format!("missing tensor `{k}` (a YOLOv8 state_dict names it)"),
        })
    }

    fn err(&self, k: &str, e: candle_core::Error) -> DetectError {
        DetectError::Weights {
            file: self.file.display().to_string(),
            detail: format!("`{k}`: {e}"),
        }
    }

    /// `p.conv` + `p.bn` (folded), or `p.conv` with its own bias (fused checkpoints).
    fn conv(&self, p: &str, stride: usize) -> Result<Conv, DetectError> {
        let wk = format!("{p}.conv.weight");
        let w = self.get(&wk)?;
        let (co, _, k, k2) = w.dims4().map_err(|e| self.err(&wk, e))?;
        if k != k2 || k % 2 == 0 {
            return Err(DetectError::Weights {
                file: self.file.display().to_string(),
                detail: format!("`{wk}` has a {k} x {k2} kernel (odd, square expected)"),
            });
        }
        let (w, b) = if let Some(b) = self.t.get(&format!("{p}.conv.bias")) {
            (w.clone(), b.clone())
        } else {
            let bn = |n: &str| self.get(&format!("{p}.bn.{n}"));
            let (g, beta, mean, var) = (
                bn("weight")?,
                bn("bias")?,
                bn("running_mean")?,
                bn("running_var")?,
            );
            let fold = || -> candle_core::Result<(Tensor, Tensor)> {
                let s = (g / (var + BN_EPS)?.sqrt()?)?;
                let w = w.broadcast_mul(&s.reshape((co, 1, 1, 1))?)?;
                let b = (beta - (mean * &s)?)?;
                Ok((w, b))
            };
            fold().map_err(|e| self.err(&format!("{p}.bn"), e))?
        };
        let b = b.reshape((1, co, 1, 1)).map_err(|e| self.err(p, e))?;
        Ok(Conv {
            w,
            b,
            stride,
            pad: k / 2,
            act: true,
        })
    }

    /// A plain `nn.Conv2d` with bias (the head's last layer), no activation.
    fn plain(&self, p: &str) -> Result<Conv, DetectError> {
        let w = self.get(&format!("{p}.weight"))?.clone();
        let co = w.dim(0).map_err(|e| self.err(p, e))?;
        let b = self
            .get(&format!("{p}.bias"))?
            .reshape((1, co, 1, 1))
            .map_err(|e| self.err(p, e))?;
        Ok(Conv {
            w,
            b,
            stride: 1,
            pad: 0,
            act: false,
        })
    }

    fn c2f(&self, p: &str, add: bool) -> Result<C2f, DetectError> {
        let mut m = Vec::new();
        while self
            .t
            .contains_key(&format!("{p}.m.{}.cv1.conv.weight", m.len()))
        {
            let q = format!("{p}.m.{}", m.len());
            m.push(Bottleneck {
                cv1: self.conv(&format!("{q}.cv1"), 1)?,
                cv2: self.conv(&format!("{q}.cv2"), 1)?,
                add,
            });
        }
        Ok(C2f {
            cv1: self.conv(&format!("{p}.cv1"), 1)?,
            cv2: self.conv(&format!("{p}.cv2"), 1)?,
            m,
        })
    }
}

impl YoloV8 {
    /// Loads a YOLOv8 `state_dict` from `file`.
    pub fn load(file: &Path) -> Result<Self, DetectError> {
        crate::threads::pin();
        let t = candle_core::safetensors::load(file, &Device::Cpu).map_err(|e| {
            DetectError::Weights {
                file: file.display().to_string(),
                detail: e.to_string(),
            }
        })?;
        let t: HashMap<String, Tensor> = t
            .into_iter()
            .map(|(k, v)| Ok((k, v.to_dtype(candle_core::DType::F32)?)))
            .collect::<candle_core::Result<_>>()
            .map_err(|e| DetectError::Weights {
                file: file.display().to_string(),
                detail: e.to_string(),
            })?;
        let w = Weights { t: &t, file };
        let mut convs = HashMap::new();
        for i in DOWN {
            convs.insert(i, w.conv(&format!("model.{i}"), 2)?);
        }
        let mut c2f = HashMap::new();
        for (i, add) in C2F {
            c2f.insert(i, w.c2f(&format!("model.{i}"), add)?);
        }
        let sppf = Sppf {
            cv1: w.conv("model.9.cv1", 1)?,
            cv2: w.conv("model.9.cv2", 1)?,
        };
        let mut head = Vec::new();
        for l in 0..3 {
            let level = |which: &str| -> Result<[Conv; 3], DetectError> {
                let p = format!("model.22.{which}.{l}");
                Ok([
                    w.conv(&format!("{p}.0"), 1)?,
                    w.conv(&format!("{p}.1"), 1)?,
                    w.plain(&format!("{p}.2"))?,
                ])
            };
            head.push(HeadLevel {
                reg: level("cv2")?,
                cls: level("cv3")?,
            });
        }
        let bins = head[0].reg[2].w.dim(0)?;
        if bins != 4 * REG_MAX {
            return Err(DetectError::Weights {
                file: file.display().to_string(),
                detail: format!("box head has {bins} outputs, YOLOv8 has {}", 4 * REG_MAX),
            });
        }
        let classes = head[0].cls[2].w.dim(0)?;
        Ok(Self {
            convs,
            c2f,
            sppf,
            head,
            classes,
        })
    }

    /// The raw head output `[4·16 + classes, anchors]` for a `[1, 3, S, S]` input (S a multiple
    /// of 32).
    pub fn forward(&self, x: &Tensor) -> Result<Tensor, DetectError> {
        let conv = |i: usize, x: &Tensor| self.convs[&i].forward(x);
        let c2f = |i: usize, x: &Tensor| self.c2f[&i].forward(x);
        let up = |x: &Tensor| -> candle_core::Result<Tensor> {
            let (_, _, h, w) = x.dims4()?;
            x.upsample_nearest2d(h * 2, w * 2)
        };
        let x = conv(1, &conv(0, x)?)?;
        let x = c2f(2, &x)?;
        let p3 = c2f(4, &conv(3, &x)?)?;
        let p4 = c2f(6, &conv(5, &p3)?)?;
        let p5 = self.sppf.forward(&c2f(8, &conv(7, &p4)?)?)?;
        let n4 = c2f(12, &Tensor::cat(&[up(&p5)?, p4], 1)?)?;
        let o3 = c2f(15, &Tensor::cat(&[up(&n4)?, p3], 1)?)?;
        let o4 = c2f(18, &Tensor::cat(&[conv(16, &o3)?, n4], 1)?)?;
        let o5 = c2f(21, &Tensor::cat(&[conv(19, &o4)?, p5], 1)?)?;
        let mut levels = Vec::with_capacity(3);
        for (f, h) in [o3, o4, o5].iter().zip(&self.head) {
            let run = |c: &[Conv; 3]| -> candle_core::Result<Tensor> {
                c[2].forward(&c[1].forward(&c[0].forward(f)?)?)
            };
            let y = Tensor::cat(&[run(&h.reg)?, run(&h.cls)?], 1)?;
            let (_, ch, hh, ww) = y.dims4()?;
            levels.push(y.reshape((ch, hh * ww))?);
        }
        Ok(Tensor::cat(&levels, 1)?)
    }
}

/// The network with its pre- and post-processing.
pub struct YoloDetector {
    pub net: YoloV8,
    pub cfg: YoloConfig,
}

impl YoloDetector {
    pub fn load(cfg: &YoloConfig) -> Result<Self, DetectError> {
        if cfg.input == 0 || !cfg.input.is_multiple_of(32) || cfg.input > 2048 {
            return Err(DetectError::Input(format!(
                "input size {} is not a multiple of 32 up to 2048",
                cfg.input
            )));
        }
        Ok(Self {
            net: YoloV8::load(&cfg.weights)?,
            cfg: cfg.clone(),
        })
    }

    /// Detections of an RGB image (`w x h x 3`), boxes in its pixels, best first.
    pub fn detect(&self, rgb: &[u8], w: usize, h: usize) -> Result<Vec<Detection>, DetectError> {
        let s = self.cfg.input;
        let (chw, lb) = letterbox(rgb, w, h, s)?;
        let x = Tensor::from_vec(chw, (1, 3, s, s), &Device::Cpu)?;
        let head = self.net.forward(&x)?;
        let cands = decode_head(&head, s)?;
        let mut d = nms(&cands, self.cfg.conf, self.cfg.iou, self.cfg.max_det);
        for det in &mut d {
            det.bbox = lb.to_image(det.bbox);
        }
        Ok(d)
    }
}

/// Channel widths and C2f depths of a YOLOv8 scale: `[P1, P2, P3, P4, P5]` output channels and
/// bottlenecks in layers 2, 4, 6, 8 (the neck's C2f take the first and last of those).
#[derive(Debug, Clone, Copy)]
pub struct Scale {
    pub ch: [usize; 5],
    pub depth: [usize; 4],
}

impl Scale {
    /// YOLOv8n (width 0.25, depth 0.33).
    pub const N: Scale = Scale {
        ch: [16, 32, 64, 128, 256],
        depth: [1, 2, 2, 1],
    };
    /// A test-sized network (4–32 channels, one bottleneck per C2f): the whole graph in
    /// milliseconds.
    pub const TINY: Scale = Scale {
        ch: [4, 8, 16, 16, 32],
        depth: [1, 1, 1, 1],
    };
}

/// Random tensors under Ultralytics' names.
struct Gen {
    state: u64,
    t: HashMap<String, Tensor>,
}

impl Gen {
    fn uniform(&mut self, n: usize, lo: f32, hi: f32) -> Vec<f32> {
        (0..n)
            .map(|_| {
                self.state = self
                    .state
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                lo + (hi - lo) * ((self.state >> 40) as f32 / (1u64 << 24) as f32)
            })
            .collect()
    }

    fn put(&mut self, k: String, v: Vec<f32>, shape: &[usize]) {
        let x = Tensor::from_vec(v, shape, &Device::Cpu).expect("shape matches");
        self.t.insert(k, x);
    }

    fn random(&mut self, k: String, shape: &[usize], lo: f32, hi: f32) {
        let v = self.uniform(shape.iter().product(), lo, hi);
        self.put(k, v, shape);
    }

    fn conv(&mut self, p: &str, ci: usize, co: usize, k: usize) {
        let bound = 1.0 / ((ci * k * k) as f32).sqrt();
        self.random(format!("{p}.conv.weight"), &[co, ci, k, k], -bound, bound);
        self.random(format!("{p}.bn.weight"), &[co], 0.5, 1.5);
        self.random(format!("{p}.bn.bias"), &[co], -0.2, 0.2);
        self.random(format!("{p}.bn.running_mean"), &[co], -0.1, 0.1);
        self.random(format!("{p}.bn.running_var"), &[co], 0.5, 1.5);
        self.put(format!("{p}.bn.num_batches_tracked"), vec![0.0], &[1]);
    }

    fn c2f(&mut self, i: usize, ci: usize, co: usize, n: usize) {
        let h = co / 2;
        self.conv(&format!("model.{i}.cv1"), ci, 2 * h, 1);
        for j in 0..n {
            self.conv(&format!("model.{i}.m.{j}.cv1"), h, h, 3);
            self.conv(&format!("model.{i}.m.{j}.cv2"), h, h, 3);
        }
        self.conv(&format!("model.{i}.cv2"), (2 + n) * h, co, 1);
    }
}

/// Writes a YOLOv8 `state_dict` of `scale` with `classes` classes and random weights (uniform,
/// fan-in scaled; random batch-norm statistics) to `file`: for tests and benchmarks, whose results
/// do not depend on trained values. Deterministic in `seed`.
pub fn write_random_checkpoint(
    file: &Path,
    scale: Scale,
    classes: usize,
    seed: u64,
) -> Result<(), DetectError> {
    let mut g = Gen {
        state: seed ^ 0x9E37_79B9_7F4A_7C15,
        t: HashMap::new(),
    };
    let [a, b, c, d, e] = scale.ch;
    let [n2, n4, n6, n8] = scale.depth;
    g.conv("model.0", 3, a, 3);
    g.conv("model.1", a, b, 3);
    g.c2f(2, b, b, n2);
    g.conv("model.3", b, c, 3);
    g.c2f(4, c, c, n4);
    g.conv("model.5", c, d, 3);
    g.c2f(6, d, d, n6);
    g.conv("model.7", d, e, 3);
    g.c2f(8, e, e, n8);
    g.conv("model.9.cv1", e, e / 2, 1);
    g.conv("model.9.cv2", e / 2 * 4, e, 1);
    g.c2f(12, e + d, d, n8);
    g.c2f(15, d + c, c, n8);
    g.conv("model.16", c, c, 3);
    g.c2f(18, c + d, d, n8);
    g.conv("model.19", d, d, 3);
    g.c2f(21, d + e, e, n8);
    let (c2, c3) = (16usize.max(c / 4).max(4 * REG_MAX), c.max(classes.min(100)));
    for (l, ch) in [c, d, e].into_iter().enumerate() {
        for (which, hidden, out) in [("cv2", c2, 4 * REG_MAX), ("cv3", c3, classes)] {
            let p = format!("model.22.{which}.{l}");
            g.conv(&format!("{p}.0"), ch, hidden, 3);
            g.conv(&format!("{p}.1"), hidden, hidden, 3);
            let bound = 1.0 / (hidden as f32).sqrt();
            g.random(format!("{p}.2.weight"), &[out, hidden, 1, 1], -bound, bound);
            g.random(format!("{p}.2.bias"), &[out], -1.0, 1.0);
        }
    }
    // The fixed DFL projection Ultralytics keeps in the state_dict (unused here).
    g.put(
        "model.22.dfl.conv.weight".into(),
        (0..REG_MAX).map(|k| k as f32).collect(),
        &[1, REG_MAX, 1, 1],
    );
    candle_core::safetensors::save(&g.t, file).map_err(|e| DetectError::Weights {
        file: file.display().to_string(),
        detail: e.to_string(),
    })
}
