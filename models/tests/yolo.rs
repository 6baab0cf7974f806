//! The CPU detector on a tiny random YOLOv8 the test writes: the box decode and NMS checked
//! against a second, plain-loop implementation of the same decode on the same head tensor; the
//! batch-norm folding against a checkpoint the test folds itself; bad files and inputs refused
//! with errors that name them.

use candle_core::{Device, Tensor};
use instructnav_models::detect::decode::{anchors, decode_head, REG_MAX};
use instructnav_models::detect::letterbox::letterbox;
use instructnav_models::detect::yolo::{write_random_checkpoint, Scale, YoloV8};
use instructnav_models::detect::{YoloConfig, YoloDetector};
use std::collections::HashMap;

const TINY: Scale = Scale::TINY;
const CLASSES: usize = 5;

/// The decode written out per anchor: softmax by hand, expectation, edges, sigmoid, best class.
fn reference_decode(head: &[Vec<f32>], size: usize) -> Vec<(usize, f32, [f32; 4])> {
    let a = head[0].len();
    let mut out = Vec::with_capacity(a);
    let mut k = 0;
    for stride in [8usize, 16, 32] {
        let n = size / stride;
        for gy in 0..n {
            for gx in 0..n {
                let mut d = [0f32; 4];
                for (side, dv) in d.iter_mut().enumerate() {
                    let logits: Vec<f32> =
                        (0..REG_MAX).map(|b| head[side * REG_MAX + b][k]).collect();
                    let m = logits.iter().cloned().fold(f32::MIN, f32::max);
                    let e: Vec<f32> = logits.iter().map(|l| (l - m).exp()).collect();
                    let z: f32 = e.iter().sum();
                    *dv = e.iter().enumerate().map(|(b, v)| b as f32 * v / z).sum();
                }
                let (cx, cy, s) = (gx as f32 + 0.5, gy as f32 + 0.5, stride as f32);
                let mut best = (0, f32::MIN);
                for c in 0..head.len() - 4 * REG_MAX {
                    let p = 1.0 / (1.0 + (-head[4 * REG_MAX + c][k]).exp());
                    if p > best.1 {
                        best = (c, p);
                    }
                }
                out.push((
                    best.0,
                    best.1,
                    [
                        (cx - d[0]) * s,
                        (cy - d[1]) * s,
                        (cx + d[2]) * s,
                        (cy + d[3]) * s,
                    ],
                ));
                k += 1;
            }
        }
    }
    assert_eq!(k, a);
    out
}

/// Greedy NMS written with suppression flags.
fn reference_nms(c: &[(usize, f32, [f32; 4])], conf: f32, iou: f32) -> Vec<(usize, f32, [f32; 4])> {
    let mut idx: Vec<usize> = (0..c.len()).filter(|&i| c[i].1 >= conf).collect();
    idx.sort_by(|&a, &b| c[b].1.partial_cmp(&c[a].1).unwrap());
    let mut gone = vec![false; c.len()];
    let mut out = Vec::new();
    for (n, &i) in idx.iter().enumerate() {
        if gone[i] {
            continue;
        }
        out.push(c[i]);
        for &j in &idx[n + 1..] {
            let (a, b) = (c[i].2, c[j].2);
            let iw = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
            let ih = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
            let u = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - iw * ih;
            if c[j].0 == c[i].0 && u > 0.0 && iw * ih / u > iou {
                gone[j] = true;
            }
        }
    }
    out
}

fn image(w: usize, h: usize) -> Vec<u8> {
    (0..w * h * 3).map(|i| ((i * 7919) % 251) as u8).collect()
}

#[test]
fn decode_and_nms_match_a_plain_implementation_on_the_same_head() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("tiny.safetensors");
    write_random_checkpoint(&file, TINY, CLASSES, 7).unwrap();
    let size = 64;
    let det = YoloDetector::load(&YoloConfig {
        weights: file,
        input: size,
        conf: 0.3,
        iou: 0.5,
        max_det: 1000,
    })
    .unwrap();
    assert_eq!(det.net.classes, CLASSES);
    let (w, h) = (100, 70);
    let rgb = image(w, h);
    let (chw, lb) = letterbox(&rgb, w, h, size).unwrap();
    let x = Tensor::from_vec(chw, (1, 3, size, size), &Device::Cpu).unwrap();
    let head = det.net.forward(&x).unwrap();
    assert_eq!(head.dims(), [4 * REG_MAX + CLASSES, anchors(size).len()]);
    let rows = head.to_vec2::<f32>().unwrap();
    let ours = decode_head(&head, size).unwrap();
    let theirs = reference_decode(&rows, size);
    assert_eq!(ours.len(), theirs.len());
    for (a, b) in ours.iter().zip(&theirs) {
        assert_eq!(a.0, b.0, "best class");
        assert!((a.1 - b.1).abs() < 1e-5, "score {a:?} vs {b:?}");
        for k in 0..4 {
            assert!((a.2[k] - b.2[k]).abs() < 1e-3, "box {a:?} vs {b:?}");
        }
    }
    // The whole detector: NMS and the letterbox undone, against the plain versions.
    let got = det.detect(&rgb, w, h).unwrap();
    let want: Vec<_> = reference_nms(&theirs, 0.3, 0.5)
        .into_iter()
        .map(|(c, s, b)| (c, s, lb.to_image(b)))
        .collect();
    assert!(!want.is_empty(), "random weights give some boxes over 0.3");
    assert_eq!(got.len(), want.len());
    for (g, (c, s, b)) in got.iter().zip(&want) {
        assert_eq!(g.class, *c);
        assert!((g.score - s).abs() < 1e-5);
        for k in 0..4 {
            assert!((g.bbox[k] - b[k]).abs() < 1e-2, "{g:?} vs {b:?}");
            assert!(g.bbox[k] >= 0.0 && g.bbox[k] <= [w, h][k % 2] as f32);
        }
    }
}

/// The batch norms folded at load give what the same network gives with the folding done here,
/// in plain loops, into convolutions with a bias (a "fused" checkpoint).
#[test]
fn batch_norm_folding_matches_a_fused_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let raw = dir.path().join("raw.safetensors");
    write_random_checkpoint(&raw, TINY, CLASSES, 3).unwrap();
    let t = candle_core::safetensors::load(&raw, &Device::Cpu).unwrap();
    let mut fused: HashMap<String, Tensor> = HashMap::new();
    for (k, v) in &t {
        let Some(p) = k.strip_suffix(".conv.weight") else {
            if !k.contains(".bn.") {
                fused.insert(k.clone(), v.clone());
            }
            continue;
        };
        let Some(g) = t.get(&format!("{p}.bn.weight")) else {
            fused.insert(k.clone(), v.clone()); // the DFL projection: no batch norm
            continue;
        };
        let w = v.to_vec1_flat();
        let g = g.to_vec1::<f32>().unwrap();
        let b = t[&format!("{p}.bn.bias")].to_vec1::<f32>().unwrap();
        let m = t[&format!("{p}.bn.running_mean")].to_vec1::<f32>().unwrap();
        let var = t[&format!("{p}.bn.running_var")].to_vec1::<f32>().unwrap();
        let co = g.len();
        let per = w.len() / co;
        let mut fw = w.clone();
        let mut fb = vec![0f32; co];
        for o in 0..co {
            let s = g[o] / (var[o] + 1e-3).sqrt();
            for x in &mut fw[o * per..(o + 1) * per] {
                *x *= s;
            }
            fb[o] = b[o] - m[o] * s;
        }
        fused.insert(
            k.clone(),
            Tensor::from_vec(fw, v.dims(), &Device::Cpu).unwrap(),
        );
        fused.insert(
            format!("{p}.conv.bias"),
            Tensor::from_vec(fb, co, &Device::Cpu).unwrap(),
        );
    }
    let fused_file = dir.path().join("fused.safetensors");
    candle_core::safetensors::save(&fused, &fused_file).unwrap();
    let x = Tensor::from_vec(
        (0..3 * 64 * 64)
            .map(|i| (i % 97) as f32 / 97.0)
            .collect::<Vec<_>>(),
        (1, 3, 64, 64),
        &Device::Cpu,
    )
    .unwrap();
    let a = YoloV8::load(&raw).unwrap().forward(&x).unwrap();
    let b = YoloV8::load(&fused_file).unwrap().forward(&x).unwrap();
    let diff = (a - b)
        .unwrap()
        .abs()
        .unwrap()
        .max_all()
        .unwrap()
        .to_scalar::<f32>()
        .unwrap();
    assert!(diff < 1e-3, "max difference {diff}");
}

trait Flat {
    fn to_vec1_flat(&self) -> Vec<f32>;
}

impl Flat for Tensor {
    fn to_vec1_flat(&self) -> Vec<f32> {
        self.flatten_all().unwrap().to_vec1::<f32>().unwrap()
    }
}

#[test]
fn bad_files_and_inputs_are_refused_with_their_names() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("tiny.safetensors");
    write_random_checkpoint(&file, TINY, CLASSES, 1).unwrap();
    let cfg = |input: usize, weights: std::path::PathBuf| YoloConfig {
        weights,
        input,
        ..Default::default()
    };
    let e = YoloDetector::load(&cfg(100, file.clone()))
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("multiple of 32"), "{e}");
    let e = YoloDetector::load(&cfg(64, dir.path().join("missing.safetensors")))
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("missing.safetensors"), "{e}");
    // A checkpoint without one of its tensors names the tensor and the file.
    let mut t = candle_core::safetensors::load(&file, &Device::Cpu).unwrap();
    t.remove("model.15.cv2.conv.weight");
    let cut = dir.path().join("cut.safetensors");
    candle_core::safetensors::save(&t, &cut).unwrap();
    let e = YoloDetector::load(&cfg(64, cut)).err().unwrap().to_string();
    assert!(
        e.contains("cut.safetensors") && e.contains("model.15.cv2.conv.weight"),
        "{e}"
    );
    // Not a safetensors file at all.
    let junk = dir.path().join("junk.safetensors");
    std::fs::write(&junk, b"\xff\xff\xff\xff\xff\xff\xff\x7f not a header").unwrap();
    let e = YoloDetector::load(&cfg(64, junk))
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("junk.safetensors"), "{e}");
    // A buffer that is not the image it claims to be.
    let det = YoloDetector::load(&cfg(64, file)).unwrap();
    assert!(det.detect(&[0; 10], 4, 4).is_err());
}
