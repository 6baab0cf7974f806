//! The YOLOv8 head's output to boxes (anchor-free, distribution focal loss) and non-maximum
//! suppression.
//!
//! The head gives, per anchor (the centre `(i + 0.5, j + 0.5)` of every cell of the stride-8,
//! 16 and 32 grids, in that order), `4 · R` box logits (R = 16 bins for each of the distances to
//! the left, top, right and bottom edges) and one logit per class. A distance is the expectation
//! of its bins' softmax, `d = Σ_k k · softmax(l)_k`, in stride units; the box is
//! `(cx − d_l, cy − d_t, cx + d_r, cy + d_b) · stride`; class scores are `sigmoid(logit)`. Each
//! anchor keeps its best class; those scoring at least `conf` go through per-class NMS: in score
//! order, a box is dropped when its IoU with a kept box of its class exceeds `iou`; at most
//! `max_det` are kept.

use super::DetectError;
use candle_core::{DType, Device, Tensor};

/// One detection: a class index, its score in (0, 1), and the box `[x0, y0, x1, y1]` in pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Detection {
    pub class: usize,
    pub score: f32,
    pub bbox: [f32; 4],
}

/// Bins per box side in YOLOv8's head.
pub const REG_MAX: usize = 16;

/// The anchor centres and strides of a `size x size` input for strides 8, 16, 32: `(cx, cy,
/// stride)` in grid units, level by level, row by row.
pub fn anchors(size: usize) -> Vec<(f32, f32, f32)> {
    let mut out = Vec::new();
    for stride in [8usize, 16, 32] {
        let n = size.div_ceil(stride);
        for j in 0..n {
            for i in 0..n {
                out.push((i as f32 + 0.5, j as f32 + 0.5, stride as f32));
            }
        }
    }
    out
}

/// The head output `[4·R + nc, A]` to the best class and box of every anchor (boxes in network
/// pixels), with candle ops.
pub fn decode_head(head: &Tensor, size: usize) -> Result<Vec<(usize, f32, [f32; 4])>, DetectError> {
    let (ch, a) = head.dims2()?;
    let nc = ch
        .checked_sub(4 * REG_MAX)
        .filter(|&n| n > 0)
        .ok_or_else(|| {
            DetectError::Run(format!(
                "head has {ch} channels, fewer than {} + 1",
                4 * REG_MAX
            ))
        })?;
    let anchors = anchors(size);
    if anchors.len() != a {
        return Err(DetectError::Run(format!(
            "head has {a} anchors, a {size} x {size} input has {}",
            anchors.len()
        )));
    }
    // [4, R, A] → softmax over the bins → expectation with 0..R.
    let reg = head.narrow(0, 0, 4 * REG_MAX)?.reshape((4, REG_MAX, a))?;
    let p = candle_nn::ops::softmax(&reg, 1)?;
    let bins = Tensor::arange(0f32, REG_MAX as f32, &Device::Cpu)?.reshape((1, REG_MAX, 1))?;
    let dist = p.broadcast_mul(&bins)?.sum(1)?; // [4, A]
    let cls = candle_nn::ops::sigmoid(&head.narrow(0, 4 * REG_MAX, nc)?)?; // [nc, A]
    let best = cls.argmax(0)?.to_dtype(DType::U32)?.to_vec1::<u32>()?;
    let score = cls.max(0)?.to_vec1::<f32>()?;
    let dist = dist.to_dtype(DType::F32)?.to_vec2::<f32>()?;
    Ok((0..a)
        .map(|k| {
            let (cx, cy, s) = anchors[k];
            let b = [
                (cx - dist[0][k]) * s,
                (cy - dist[1][k]) * s,
                (cx + dist[2][k]) * s,
                (cy + dist[3][k]) * s,
            ];
            (best[k] as usize, score[k], b)
        })
        .collect())
}

/// Intersection over union of two boxes (0 when either is empty).
pub fn iou(a: [f32; 4], b: [f32; 4]) -> f32 {
    let area = |b: [f32; 4]| (b[2] - b[0]).max(0.0) * (b[3] - b[1]).max(0.0);
    let w = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let h = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    let inter = w * h;
    let union = area(a) + area(b) - inter;
    if union > 0.0 {
        inter / union
    } else {
        0.0
    }
}

/// Per-class NMS of `(class, score, box)` candidates scoring at least `conf`; at most `max_det`
/// kept, best first. Non-finite scores or boxes are dropped.
pub fn nms(
    candidates: &[(usize, f32, [f32; 4])],
    conf: f32,
    iou_max: f32,
    max_det: usize,
) -> Vec<Detection> {
    let mut c: Vec<&(usize, f32, [f32; 4])> = candidates
        .iter()
        .filter(|(_, s, b)| *s >= conf && s.is_finite() && b.iter().all(|v| v.is_finite()))
        .collect();
    c.sort_by(|a, b| b.1.total_cmp(&a.1));
    let mut kept: Vec<Detection> = Vec::new();
    for &&(class, score, bbox) in &c {
        if kept.len() == max_det {
            break;
        }
        if kept
            .iter()
            .any(|k| k.class == class && iou(k.bbox, bbox) > iou_max)
        {
            continue;
        }
        kept.push(Detection { class, score, bbox });
    }
    kept
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nms_keeps_the_best_of_overlapping_boxes_per_class() {
        let c = [
            (0, 0.9, [0.0, 0.0, 10.0, 10.0]),
            (0, 0.8, [1.0, 1.0, 11.0, 11.0]), // IoU 0.68 with the first: dropped
            (1, 0.7, [1.0, 1.0, 11.0, 11.0]), // another class: kept
            (0, 0.6, [20.0, 20.0, 30.0, 30.0]),
            (0, 0.1, [40.0, 40.0, 50.0, 50.0]), // under conf
            (0, f32::NAN, [0.0, 0.0, 1.0, 1.0]),
        ];
        let k = nms(&c, 0.25, 0.5, 10);
        assert_eq!(k.len(), 3);
        assert_eq!((k[0].class, k[1].class, k[2].class), (0, 1, 0));
        assert_eq!(nms(&c, 0.25, 0.5, 1).len(), 1);
        assert!((iou([0.0, 0.0, 2.0, 2.0], [1.0, 0.0, 3.0, 2.0]) - 1.0 / 3.0).abs() < 1e-6);
    }

    #[test]
    fn anchors_cover_the_three_grids() {
        let a = anchors(64);
        assert_eq!(a.len(), 64 + 16 + 4);
        assert_eq!(a[0], (0.5, 0.5, 8.0));
        assert_eq!(a[64], (0.5, 0.5, 16.0));
        assert_eq!(a[83], (1.5, 1.5, 32.0));
    }
}
