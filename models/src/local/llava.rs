//! LLaVA 1.5 / 1.6 (LLaVA-NeXT) on candle's `llava` module: the local vision backend behind the
//! intuition map. A checkpoint directory in the original (liuhaotian) layout: `config.json`,
//! `tokenizer.json`, `*.safetensors`; the CLIP tower's shape comes from a `vision_config` object in
//! `config.json` when there is one, else CLIP ViT-L/14-336 as LLaVA ships it.
//!
//! Images are prepared as CLIP's processor does, for the tower's input size `S`:
//! - `pad` / `square` (1.5): expanded to a square filled with the mean colour, resized to `S x S`;
//! - `anyres` (1.6): the grid resolution from `image_grid_pinpoints` that keeps the most of the
//!   image is chosen (candle's `select_best_resolution`), the image is resized to fit it and padded,
//!   cut into `S x S` tiles, and the whole image resized to `S x S` goes first: `1 + tiles` crops.
//!
//! Resizing is bicubic (Catmull-Rom), pixels are rescaled to [0, 1] and normalised by CLIP's mean and
//! standard deviation. The prompt is the checkpoint's own chat template when it ships one
//! (`chat_template` in `tokenizer_config.json` or `chat_template.json`, as the llava-hf
//! checkpoints do: ChatML for LLaVA 1.6 34B, `[INST]` for 1.6 Mistral, `USER: … ASSISTANT:` for
//! Vicuna), rendered by [`super::template`] with each image as `<image>`; otherwise
//! `USER: <image>\n{text} ASSISTANT:` (the Vicuna and Llama LLaVA format). Generation is greedy up
//! to `max_tokens` or EOS.

use super::common::ModelError;
use super::tokenizer::GgufTokenizer;
use crate::chat::{ChatRequest, Completion, Part, Role, TextBackend};
use crate::BackendError;
use base64::Engine;
use candle_core::{DType, Device, Tensor, D};
use candle_transformers::models::clip::text_model::Activation;
use candle_transformers::models::clip::vision_model::ClipVisionConfig;
use candle_transformers::models::llama::Cache;
use candle_transformers::models::llava::config::LLaVAConfig;
use candle_transformers::models::llava::utils::select_best_resolution;
use candle_transformers::models::llava::LLaVA;
use std::path::{Path, PathBuf};
use std::sync::mpsc;

/// CLIP's normalisation.
const MEAN: [f32; 3] = [0.481_454_66, 0.457_827_5, 0.408_210_73];
const STD: [f32; 3] = [0.268_629_54, 0.261_302_6, 0.275_777_1];

/// The model; not `Send` (candle's projector holds boxed modules), so [`LlavaBackend`] runs it on a
/// thread of its own.
pub struct Llava {
    dir: PathBuf,
    model: LLaVA,
    config: LLaVAConfig,
    clip: ClipVisionConfig,
    tok: GgufTokenizer,
    device: Device,
    /// The checkpoint's chat template, if it ships one.
    template: Option<super::template::JinjaTemplate>,
}

/// The chat template a checkpoint directory ships (`tokenizer_config.json`'s `chat_template`,
/// else `chat_template.json`'s), with the tokenizer's BOS / EOS where the file names none.
fn checkpoint_template(
    dir: &Path,
    tok: &GgufTokenizer,
) -> Result<Option<super::template::JinjaTemplate>, ModelError> {
    for name in ["tokenizer_config.json", "chat_template.json"] {
        let f = dir.join(name);
        let Ok(text) = std::fs::read_to_string(&f) else {
            continue;
        };
        if !text.contains("\"chat_template\"") {
            continue;
        }
        let mut t = super::template::from_tokenizer_config(&f).map_err(|e| ModelError::File {
            file: f.display().to_string(),
            message: e.detail,
        })?;
        let token = |id: u32| tok.token_text(id).unwrap_or_default();
        if t.bos_token.is_empty() {
            t.bos_token = token(tok.bos);
        }
        if t.eos_token.is_empty() {
            t.eos_token = token(tok.eos);
        }
        return Ok(Some(t));
    }
    Ok(None)
}

/// The CLIP tower of `config.json`'s `vision_config` (Hugging Face key names), if present.
fn vision_config(v: &serde_json::Value) -> Option<ClipVisionConfig> {
    let vc = v.get("vision_config")?;
    let u = |k: &str| vc.get(k).and_then(|x| x.as_u64()).map(|x| x as usize);
    Some(ClipVisionConfig {
        embed_dim: u("hidden_size")?,
        activation: Activation::QuickGelu,
        intermediate_size: u("intermediate_size")?,
        num_hidden_layers: u("num_hidden_layers")?,
        num_attention_heads: u("num_attention_heads")?,
        projection_dim: u("projection_dim").unwrap_or(768),
        num_channels: 3,
        image_size: u("image_size")?,
        patch_size: u("patch_size")?,
    })
}

impl Llava {
    pub fn load(dir: &Path) -> Result<Self, ModelError> {
        crate::threads::pin();
        let err = |f: &Path, m: String| ModelError::File {
            file: f.display().to_string(),
            message: m,
        };
        let cfg_path = dir.join("config.json");
        let text = std::fs::read_to_string(&cfg_path).map_err(|e| err(&cfg_path, e.to_string()))?;
        let raw: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| err(&cfg_path, e.to_string()))?;
        let config: LLaVAConfig =
            serde_json::from_value(raw.clone()).map_err(|e| err(&cfg_path, e.to_string()))?;
        let clip = vision_config(&raw).unwrap_or_else(ClipVisionConfig::clip_vit_large_patch14_336);
        let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
            .map_err(|e| err(dir, e.to_string()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "safetensors"))
            .collect();
        files.sort();
        if files.is_empty() {
            return Err(err(dir, "no *.safetensors file in this directory".into()));
        }
        let device = Device::Cpu;
        // SAFETY: the files are memory-mapped read-only for the model's lifetime; they must not be
        // modified while it runs (as for any memory-mapped checkpoint).
        let vb = unsafe {
            candle_nn::VarBuilder::from_mmaped_safetensors(&files, DType::F32, &device)
                .map_err(|e| err(&files[0], e.to_string()))?
        };
        let model =
            LLaVA::load(vb, &config, Some(clip.clone())).map_err(|e| err(dir, e.to_string()))?;
        let tok = GgufTokenizer::from_hf_file(
            &dir.join("tokenizer.json"),
            Some(config.bos_token_id as u32),
            Some(config.eos_token_id as u32),
        )
        .map_err(|m| err(dir, m))?;
        let template = checkpoint_template(dir, &tok)?;
        Ok(Self {
            dir: dir.to_path_buf(),
            model,
            config,
            clip,
            tok,
            device,
            template,
        })
    }

    /// The crops of one PNG image as the tower takes them, `(crops, 3, S, S)`, and the image size
    /// `(width, height)`.
    pub fn preprocess(&self, png: &[u8]) -> Result<(Tensor, (u32, u32)), ModelError> {
        let img = image::load_from_memory_with_format(png, image::ImageFormat::Png)
            .map_err(|e| self.file_err(format!("image: {e}")))?
            .to_rgb8();
        let (w, h) = img.dimensions();
        let s = self.clip.image_size as u32;
        let fill = image::Rgb(MEAN.map(|m| (m * 255.0).round() as u8));
        let crops: Vec<image::RgbImage> = if self.config.image_aspect_ratio == "anyres" {
            let (gw, gh) = select_best_resolution((w, h), &self.config.image_grid_pinpoints);
            let grid = fit_and_pad(&img, gw, gh, fill);
            let mut crops = vec![resize(&img, s, s)];
            for ty in 0..gh / s {
                for tx in 0..gw / s {
                    crops.push(image::imageops::crop_imm(&grid, tx * s, ty * s, s, s).to_image());
                }
            }
            crops
        } else {
            let side = w.max(h);
            let square = fit_and_pad(&img, side, side, fill);
            vec![resize(&square, s, s)]
        };
        let n = crops.len();
        let (s, hw) = (s as usize, (s * s) as usize);
        let mut data = vec![0f32; n * 3 * hw];
        for (k, crop) in crops.iter().enumerate() {
            for (i, px) in crop.pixels().enumerate() {
                for ch in 0..3 {
                    data[(k * 3 + ch) * hw + i] = (px[ch] as f32 / 255.0 - MEAN[ch]) / STD[ch];
                }
            }
        }
        let t = Tensor::from_vec(data, (n, 3, s, s), &self.device)?;
        Ok((t, (w, h)))
    }

    fn file_err(&self, m: String) -> ModelError {
        ModelError::File {
            file: self.dir.display().to_string(),
            message: m,
        }
    }

    /// The prompt text for `req`, `<image>` where each image goes (BOS not included: the ids
    /// get it).
    pub fn prompt_text(&self, req: &ChatRequest) -> Result<String, ModelError> {
        if let Some(t) = &self.template {
            let text = t
                .render_with_images(req, Some("<image>"))
                .map_err(|e| self.file_err(e.to_string()))?;
            return Ok(match text.strip_prefix(t.bos_token.as_str()) {
                Some(rest) if !t.bos_token.is_empty() => rest.to_string(),
                _ => text,
            });
        }
        let mut text = String::new();
        for m in &req.messages {
            if m.role == Role::Assistant {
                continue;
            }
            for p in &m.parts {
                match p {
                    Part::Text { text: t } => {
                        text.push_str(t);
                        text.push('\n');
                    }
                    Part::ImagePng { .. } => text.push_str("<image>\n"),
                }
            }
        }
        Ok(format!("USER: {} ASSISTANT:", text.trim_end()))
    }

    /// The prompt's token ids with `config.image_token_index` where each image goes.
    fn input_ids(&self, req: &ChatRequest) -> Result<(Vec<i64>, Vec<Vec<u8>>), ModelError> {
        let mut images = Vec::new();
        for p in req.messages.iter().flat_map(|m| &m.parts) {
            if let Part::ImagePng { base64 } = p {
                let png = base64::engine::general_purpose::STANDARD
                    .decode(base64)
                    .map_err(|e| self.file_err(format!("image is not base64: {e}")))?;
                images.push(png);
            }
        }
        let prompt = self.prompt_text(req)?;
        if prompt.matches("<image>").count() != images.len() {
            return Err(self.file_err(format!(
                "the chat template placed {} of {} images",
                prompt.matches("<image>").count(),
                images.len()
            )));
        }
        let mut ids = vec![self.tok.bos as i64];
        for (k, chunk) in prompt.split("<image>").enumerate() {
            if k > 0 {
                ids.push(self.config.image_token_index as i64);
            }
            let enc = self
                .tok
                .encode(chunk, false)
                .map_err(|m| self.file_err(m))?;
            ids.extend(enc.iter().map(|&t| t as i64));
        }
        Ok((ids, images))
    }

    /// Greedy answer to `req` (its images in order), at most `max_tokens` tokens.
    pub fn answer(&self, req: &ChatRequest) -> Result<(String, usize, usize), ModelError> {
        let (ids, pngs) = self.input_ids(req)?;
        let mut images = Vec::with_capacity(pngs.len());
        let mut sizes = Vec::with_capacity(pngs.len());
        for png in &pngs {
            let (t, size) = self.preprocess(png)?;
            images.push(t);
            sizes.push(size);
        }
        let input = Tensor::new(ids.as_slice(), &self.device)?.unsqueeze(0)?;
        let embeds = if images.is_empty() {
            self.model.llama.embed(&input.to_dtype(DType::U32)?)?
        } else {
            self.model
                .prepare_inputs_labels_for_multimodal(&input, &images, &sizes)?
        };
        let llama_cfg = self.config.to_llama_config();
        let mut cache = Cache::new(true, DType::F32, &llama_cfg, &self.device)?;
        let prompt_len = embeds.dims()[1];
        let mut logits = self.model.forward(&embeds, 0, &mut cache)?;
        let mut out = Vec::new();
        for pos in (prompt_len..).take(req.options.max_tokens as usize) {
            let t = logits.squeeze(0)?.argmax(D::Minus1)?.to_scalar::<u32>()?;
            if t == self.tok.eos || pos + 1 >= self.config.max_position_embeddings {
                break;
            }
            out.push(t);
            let emb = self
                .model
                .llama
                .embed(&Tensor::new(&[t], &self.device)?.unsqueeze(0)?)?;
            logits = self.model.forward(&emb, pos, &mut cache)?;
        }
        let text = self.tok.decode(&out).map_err(|m| self.file_err(m))?;
        Ok((text, prompt_len, out.len()))
    }
}

/// `img` resized to fit `w x h` keeping its aspect ratio, centred on a `fill` background.
fn fit_and_pad(img: &image::RgbImage, w: u32, h: u32, fill: image::Rgb<u8>) -> image::RgbImage {
    let (iw, ih) = img.dimensions();
    let scale = (w as f32 / iw as f32).min(h as f32 / ih as f32);
    let (nw, nh) = (
        ((iw as f32 * scale).round() as u32).clamp(1, w),
        ((ih as f32 * scale).round() as u32).clamp(1, h),
    );
    let resized = resize(img, nw, nh);
    let mut out = image::RgbImage::from_pixel(w, h, fill);
    image::imageops::overlay(
        &mut out,
        &resized,
        ((w - nw) / 2) as i64,
        ((h - nh) / 2) as i64,
    );
    out
}

fn resize(img: &image::RgbImage, w: u32, h: u32) -> image::RgbImage {
    image::imageops::resize(img, w, h, image::imageops::FilterType::CatmullRom)
}

type Job = (
    ChatRequest,
    mpsc::Sender<Result<(String, usize, usize), String>>,
);

/// [`Llava`] behind [`TextBackend`]: the model lives on a worker thread that answers one request at
/// a time; the backend holds only the channel.
pub struct LlavaBackend {
    dir: PathBuf,
    jobs: mpsc::Sender<Job>,
}

impl LlavaBackend {
    /// Loads the checkpoint at `dir` on a new worker thread; its load error is returned here.
    pub fn load(dir: &Path) -> Result<Self, ModelError> {
        crate::threads::pin();
        let (jobs, inbox) = mpsc::channel::<Job>();
        let (ready_tx, ready) = mpsc::channel();
        let d = dir.to_path_buf();
        std::thread::Builder::new()
            .name("llava".into())
            .spawn(move || {
                let model = match Llava::load(&d) {
                    Ok(m) => {
                        let _ = ready_tx.send(Ok(()));
                        m
                    }
                    Err(e) => {
                        let _ = ready_tx.send(Err(e.to_string()));
                        return;
                    }
                };
                for (req, reply) in inbox {
                    let _ = reply.send(model.answer(&req).map_err(|e| e.to_string()));
                }
            })
            .map_err(|e| ModelError::File {
                file: dir.display().to_string(),
                message: format!("cannot start the model thread: {e}"),
            })?;
        let file_err = |m: String| ModelError::File {
            file: dir.display().to_string(),
            message: m,
        };
        ready
            .recv()
            .map_err(|_| file_err("the model thread stopped while loading".into()))?
            .map_err(file_err)?;
        Ok(Self {
            dir: dir.to_path_buf(),
            jobs,
        })
    }
}

impl TextBackend for LlavaBackend {
    fn name(&self) -> String {
        format!("local-vision:{}", self.dir.display())
    }

    fn generate(&mut self, req: &ChatRequest) -> Result<Completion, BackendError> {
        let err = |m: String| BackendError::Config {
            file: self.dir.display().to_string(),
            message: m,
        };
        let (tx, rx) = mpsc::channel();
        self.jobs
            .send((req.clone(), tx))
            .map_err(|_| err("the model thread has stopped".into()))?;
        let (text, prompt, gen) = rx
            .recv()
            .map_err(|_| err("the model thread has stopped".into()))?
            .map_err(err)?;
        Ok(Completion {
            text,
            prompt_tokens: Some(prompt as u32),
            completion_tokens: Some(gen as u32),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fit_and_pad_centres_the_image() {
        let img = image::RgbImage::from_pixel(40, 20, image::Rgb([255, 0, 0]));
        let out = fit_and_pad(&img, 30, 30, image::Rgb([1, 2, 3]));
        assert_eq!(out.dimensions(), (30, 30));
        assert_eq!(out.get_pixel(15, 15), &image::Rgb([255, 0, 0]));
        assert_eq!(out.get_pixel(15, 2), &image::Rgb([1, 2, 3]));
    }
}
