//! The intuition map's direction from a multimodal model (paper Sec. 3.3).
//!
//! The robot turns in place and keeps one picture per 30°: view `k` (0..12) looks at `yaw0 + k·30°`,
//! counter-clockwise. `N` of them (4, 6 or 12, evenly spaced) are tiled into one image, each tile
//! labelled with its direction id `0..N`, and sent with the intuition prompt. `Judgement: Direction
//! j` picks view `j·12/N`, whose field of view becomes the intuition map. A chosen view with no
//! navigable cell within the depth range is reported to the model and it is asked again (bounded);
//! `Stop`, an unparsable answer or a backend error leaves the map empty, and the answers are kept.
//!
//! As the paper states it (Eq. 5), the model is asked after DCoN and is given the DCoN step (action
//! and landmark) with the instruction; it may reason first, and the direction is parsed from the
//! end of its answer. [`ViewSet`] holds the pictures (on the control side); an [`IntuitionJob`]
//! carries what one query needs to wherever [`IntuitionModel`] runs (in lock-step, or on the
//! robot's decision thread).

use crate::dcon::parse::{parse_direction, Judgement};
use base64::Engine;
use instructnav_models::{ChatMessage, ChatRequest, GenerateOptions, Part, Role, TextBackend};

/// Pictures per full turn.
pub const VIEWS: usize = 12;

/// Views shown to the model unless configured otherwise (the paper's N = 6).
pub const DEFAULT_SHOWN: usize = 6;

/// One captured picture.
#[derive(Debug, Clone)]
pub struct View {
    pub yaw: f32,
    pub width: usize,
    pub height: usize,
    pub rgb: Vec<u8>,
}

/// What one intuition query gave.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct IntuitionOutcome {
    /// The chosen view's yaw, `None` for Stop or no usable answer.
    pub yaw: Option<f32>,
    /// The model's answers, one per ask.
    pub answers: Vec<String>,
    pub error: Option<String>,
}

/// The pictures of the last look-around: view `k` of 12 looks at `yaw0 + k·30°`.
#[derive(Debug, Clone)]
pub struct ViewSet {
    shown: usize,
    views: Vec<Option<View>>,
    captured_at: Option<[f32; 2]>,
}

impl ViewSet {
    /// `shown`: how many of the 12 views go to the model (4, 6 or 12).
    pub fn new(shown: usize) -> Result<Self, String> {
        if !matches!(shown, 4 | 6 | 12) {
            return Err(format!("--intuition-views {shown}: expected 4, 6 or 12"));
        }
        Ok(Self {
            shown,
            views: vec![None; VIEWS],
            captured_at: None,
        })
    }

    /// Forgets the views (a new look-around starts).
    pub fn clear(&mut self) {
        self.views.iter_mut().for_each(|v| *v = None);
        self.captured_at = None;
    }

    /// Keeps view `k` of the current look-around, taken at `(x, y)`.
    pub fn capture(&mut self, k: usize, at: [f32; 2], view: View) {
        if k < VIEWS {
            self.views[k] = Some(view);
            self.captured_at = Some(at);
        }
    }

    /// Views kept so far.
    pub fn count(&self) -> usize {
        self.views.iter().filter(|v| v.is_some()).count()
    }

    /// Whether all 12 views were taken within 0.5 m of `at`.
    pub fn fresh_at(&self, at: [f32; 2]) -> bool {
        self.views.iter().all(Option::is_some)
            && self
                .captured_at
                .is_some_and(|c| (c[0] - at[0]).hypot(c[1] - at[1]) < 0.5)
    }

    /// `(direction id, view index)` of the views shown to the model.
    pub fn shown(&self) -> impl Iterator<Item = (usize, usize)> + '_ {
        (0..self.shown).map(move |j| (j, j * VIEWS / self.shown))
    }

    /// The shown views tiled row-major (2 x 2, 3 x 2 or 4 x 3 tiles), each labelled with its id:
    /// `(width, height, rgb)`; `None` until every shown view was captured at one size.
    pub fn tile(&self) -> Option<(usize, usize, Vec<u8>)> {
        let views: Vec<&View> = self
            .shown()
            .map(|(_, k)| self.views[k].as_ref())
            .collect::<Option<_>>()?;
        let (tw, th) = (views[0].width, views[0].height);
        if views
            .iter()
            .any(|v| v.width != tw || v.height != th || v.rgb.len() != tw * th * 3)
        {
            return None;
        }
        let cols = match self.shown {
            4 => 2,
            6 => 3,
            _ => 4,
        };
        let rows = self.shown / cols;
        let (w, h) = (cols * tw, rows * th);
        let mut out = vec![0u8; w * h * 3];
        for (j, v) in views.iter().enumerate() {
            let (x0, y0) = ((j % cols) * tw, (j / cols) * th);
            for y in 0..th {
                let src = &v.rgb[y * tw * 3..(y + 1) * tw * 3];
                let d = ((y0 + y) * w + x0) * 3;
                out[d..d + tw * 3].copy_from_slice(src);
            }
            draw_label(&mut out, w, x0 + 2, y0 + 2, j);
        }
        Some((w, h, out))
    }

    /// Everything the model needs, taken now (the model may answer on another thread): the tile,
    /// each shown direction's yaw and whether `usable(yaw)` (the view holds a navigable cell within
    /// range: a pick without one is reported to the model and it is asked again).
    pub fn job(
        &self,
        template: &str,
        instruction: &str,
        usable: impl Fn(f32) -> bool,
    ) -> IntuitionJob {
        let yaws: Vec<Option<f32>> = self
            .shown()
            .map(|(_, k)| self.views[k].as_ref().map(|v| v.yaw))
            .collect();
        IntuitionJob {
            shown: self.shown,
            tile: self.tile(),
            usable: yaws.iter().map(|y| y.is_some_and(&usable)).collect(),
            yaws,
            template: template.to_string(),
            instruction: instruction.to_string(),
        }
    }
}

/// One intuition query, self-contained (see [`ViewSet::job`]).
#[derive(Debug, Clone)]
pub struct IntuitionJob {
    pub shown: usize,
    /// `(width, height, rgb)` of the tiled views; `None` without a complete look-around.
    pub tile: Option<(usize, usize, Vec<u8>)>,
    /// Per direction id: the view's yaw, and whether it holds a navigable cell within range.
    pub yaws: Vec<Option<f32>>,
    pub usable: Vec<bool>,
    pub template: String,
    pub instruction: String,
}

/// The current DCoN step, given to the model with the instruction (paper Eq. 5).
#[derive(Debug, Clone, Copy, Default)]
pub struct DconStep<'a> {
    pub action: &'a str,
    pub landmark: Option<&'a str>,
}

/// Answers per query (the first included), and the token budget of one answer: the model may
/// reason before it names the direction, which is parsed from the end of its answer.
pub const MAX_ASKS: usize = 3;
pub const MAX_TOKENS: u32 = 192;

/// The multimodal model that picks a direction.
pub struct IntuitionModel {
    backend: Box<dyn TextBackend>,
    /// Asks per query, the first included.
    pub max_asks: usize,
    /// Tokens per answer (reasoning and judgement together).
    pub max_tokens: u32,
}

impl IntuitionModel {
    pub fn new(backend: Box<dyn TextBackend>) -> Self {
        Self {
            backend,
            max_asks: MAX_ASKS,
            max_tokens: MAX_TOKENS,
        }
    }

    pub fn name(&self) -> String {
        self.backend.name()
    }

    /// Asks the model which direction to take for the DCoN `step` (paper Eq. 5: the panorama, the
    /// instruction and the current step). A pick that is not usable, or an answer that names no
    /// direction, is reported to the model and it is asked again, at most `max_asks` times.
    pub fn ask(&mut self, job: &IntuitionJob, step: DconStep) -> IntuitionOutcome {
        let mut out = IntuitionOutcome::default();
        let Some((w, h, rgb)) = &job.tile else {
            out.error = Some("no complete look-around to show".into());
            return out;
        };
        let png = match encode_png(*w, *h, rgb) {
            Ok(p) => base64::engine::general_purpose::STANDARD.encode(p),
            Err(e) => {
                out.error = Some(e);
                return out;
            }
        };
        let mut retry = String::new();
        for _ in 0..self.max_asks.max(1) {
            let prompt = PromptInputs {
                n: job.shown,
                instruction: &job.instruction,
                step,
                retry_note: &retry,
            }
            .render(&job.template);
            let req = ChatRequest {
                messages: vec![ChatMessage {
                    role: Role::User,
                    parts: vec![
                        Part::ImagePng {
                            base64: png.clone(),
                        },
                        Part::Text { text: prompt },
                    ],
                }],
                options: GenerateOptions {
                    max_tokens: self.max_tokens,
                    ..GenerateOptions::default()
                },
            };
            let text = match self.backend.generate(&req) {
                Ok(c) => c.text,
                Err(e) => {
                    out.error = Some(e.to_string());
                    return out;
                }
            };
            out.answers.push(text.clone());
            match parse_direction(&text, job.shown) {
                Ok(Judgement::Stop) => return out,
                Ok(Judgement::Direction(j)) => {
                    let j = j as usize;
                    match job.yaws.get(j).copied().flatten() {
                        Some(y) if job.usable.get(j).copied().unwrap_or(false) => {
                            out.yaw = Some(y);
                            out.error = None;
                            return out;
                        }
                        _ => {
                            retry = format!(
                                "Note: direction {j} shows no floor the robot can reach; pick another direction.\n"
                            );
                            out.error = Some(format!("direction {j} holds no navigable cell"));
                        }
                    }
                }
                Err(e) => {
                    retry = "Note: end your answer with one line, \"Judgement: Direction <id>\" or \"Judgement: Stop\".\n".into();
                    out.error = Some(e.to_string());
                }
            }
        }
        out
    }
}

/// What the intuition prompt is filled with.
#[derive(Debug, Clone, Copy)]
pub struct PromptInputs<'a> {
    /// Views shown.
    pub n: usize,
    pub instruction: &'a str,
    pub step: DconStep<'a>,
    pub retry_note: &'a str,
}

impl PromptInputs<'_> {
    /// The prompt: `{n_views}`, `{step_deg}`, `{ahead}` / `{left}` / `{behind}` / `{right}` (the
    /// ids in each quarter around the robot), `{instruction}`, `{action}`, `{landmark}` (the DCoN
    /// step; `none` without a landmark), `{retry_note}`.
    pub fn render(&self, template: &str) -> String {
        render_prompt(template, self.n, self.instruction, self.retry_note)
            .replace("{action}", self.step.action)
            .replace("{landmark}", self.step.landmark.unwrap_or("none"))
    }
}

/// The intuition prompt for `n` views: `{n_views}`, `{step_deg}`, `{ahead}` / `{left}` /
/// `{behind}` / `{right}` (the ids in each quarter around the robot), `{instruction}`,
/// `{retry_note}`.
pub fn render_prompt(template: &str, n: usize, instruction: &str, retry_note: &str) -> String {
    let step = 360 / n;
    let quarter = |lo: usize, hi: usize| -> String {
        let ids: Vec<String> = (0..n)
            .filter(|&j| {
                let a = (j * step + 45) % 360;
                a >= lo && a < hi
            })
            .map(|j| j.to_string())
            .collect();
        match ids.len() {
            0 => "none".into(),
            1 => ids[0].clone(),
            k => format!("{} and {}", ids[..k - 1].join(", "), ids[k - 1]),
        }
    };
    template
        .replace("{n_views}", &n.to_string())
        .replace("{step_deg}", &step.to_string())
        .replace("{ahead}", &quarter(0, 90))
        .replace("{left}", &quarter(90, 180))
        .replace("{behind}", &quarter(180, 270))
        .replace("{right}", &quarter(270, 360))
        .replace("{instruction}", instruction)
        .replace("{retry_note}", retry_note)
}

fn encode_png(w: usize, h: usize, rgb: &[u8]) -> Result<Vec<u8>, String> {
    let mut bytes = Vec::new();
    let mut enc = png::Encoder::new(&mut bytes, w as u32, h as u32);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut wr = enc.write_header().map_err(|e| e.to_string())?;
    wr.write_image_data(rgb).map_err(|e| e.to_string())?;
    wr.finish().map_err(|e| e.to_string())?;
    Ok(bytes)
}

/// 3 x 5 digit glyphs, one row per 3-bit number (bit 2 = left column).
const DIGITS: [[u8; 5]; 10] = [
    [7, 5, 5, 5, 7],
    [2, 6, 2, 2, 7],
    [7, 1, 7, 4, 7],
    [7, 1, 7, 1, 7],
    [5, 5, 7, 1, 1],
    [7, 4, 7, 1, 7],
    [7, 4, 7, 5, 7],
    [7, 1, 1, 1, 1],
    [7, 5, 7, 5, 7],
    [7, 5, 7, 1, 7],
];
/// Glyph pixels are this many image pixels wide.
const SCALE: usize = 3;

/// Writes `id` in black on a white box with its top-left at `(x0, y0)` of a `w`-wide RGB image.
fn draw_label(rgb: &mut [u8], w: usize, x0: usize, y0: usize, id: usize) {
    let text = id.to_string();
    let (bw, bh) = ((text.len() * 4 + 1) * SCALE, 7 * SCALE);
    let h = rgb.len() / (w * 3);
    let mut put = |x: usize, y: usize, v: u8| {
        if x < w && y < h {
            let i = (y * w + x) * 3;
            rgb[i..i + 3].fill(v);
        }
    };
    for y in 0..bh {
        for x in 0..bw {
            put(x0 + x, y0 + y, 255);
        }
    }
    for (n, ch) in text.bytes().enumerate() {
        let glyph = DIGITS[(ch - b'0') as usize];
        for (gy, row) in glyph.iter().enumerate() {
            for gx in 0..3 {
                if row >> (2 - gx) & 1 == 1 {
                    for dy in 0..SCALE {
                        for dx in 0..SCALE {
                            let x = x0 + (1 + n * 4 + gx) * SCALE + dx;
                            let y = y0 + (1 + gy) * SCALE + dy;
                            put(x, y, 0);
                        }
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prompt_names_the_ids_of_each_quarter() {
        let t = "{n_views}|{step_deg}|{ahead}|{left}|{behind}|{right}|{instruction}|{retry_note}";
        assert_eq!(render_prompt(t, 4, "go", ""), "4|90|0|1|2|3|go|");
        assert_eq!(
            render_prompt(t, 6, "go", "x"),
            "6|60|0|1 and 2|3|4 and 5|go|x"
        );
        assert_eq!(
            render_prompt(t, 12, "go", ""),
            "12|30|0, 1 and 11|2, 3 and 4|5, 6 and 7|8, 9 and 10|go|"
        );
    }

    #[test]
    fn labels_are_drawn_in_black_on_white() {
        let (w, h) = (40, 30);
        let mut rgb = vec![100u8; w * h * 3];
        draw_label(&mut rgb, w, 2, 2, 7);
        let px = |x: usize, y: usize| rgb[(y * w + x) * 3];
        // The box corner is white, the top bar of the 7 black, the image outside untouched.
        assert_eq!(px(2, 2), 255);
        assert_eq!(px(2 + SCALE + 1, 2 + SCALE + 1), 0);
        assert_eq!(px(39, 29), 100);
    }
}
