//! Chat templates: the model's own Jinja template (GGUF `tokenizer.chat_template`, or
//! `chat_template` in a Hugging Face `tokenizer_config.json` or a `.jinja` file), rendered with
//! minijinja the way Hugging Face's `apply_chat_template` renders it, or one of the hand-written
//! fallbacks (`gemma3`, `llama3`, `plain`).
//!
//! The Jinja environment matches transformers': `trim_blocks` and `lstrip_blocks` on, no trailing
//! newline kept, `raise_exception(msg)` and `strftime_now(fmt)` defined, Python's string and dict
//! methods (`.strip()`, `.title()`, `.items()` …) through minijinja-contrib's pycompat, `tojson`;
//! the context is `messages` (`role`, `content` as text), `bos_token`, `eos_token`,
//! `add_generation_prompt = true`. A template that fails to parse or raises is an error naming
//! where the template came from and what it said.

use crate::chat::{ChatRequest, Part, Role};
use serde::Serialize;
use std::path::Path;

/// Where a template comes from (`[local] template`).
#[derive(Debug, Clone, PartialEq)]
pub enum ChatTemplate {
    /// A hand-written template by name.
    Named(&'static str),
    Jinja(JinjaTemplate),
}

/// A Jinja chat template with the special tokens it may name.
#[derive(Debug, Clone, PartialEq)]
pub struct JinjaTemplate {
    pub source: String,
    /// Where it came from, for errors (`model.gguf: tokenizer.chat_template`).
    pub origin: String,
    pub bos_token: String,
    pub eos_token: String,
}

/// A template could not be found, parsed or rendered.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("chat template ({origin}): {detail}")]
pub struct TemplateError {
    pub origin: String,
    pub detail: String,
}

/// The hand-written templates.
pub const NAMED: [&str; 3] = ["gemma3", "llama3", "plain"];

impl ChatTemplate {
    pub fn named(name: &str) -> Option<Self> {
        NAMED
            .iter()
            .find(|n| **n == name)
            .map(|n| ChatTemplate::Named(n))
    }

    /// The prompt text for `req`.
    pub fn render(&self, req: &ChatRequest) -> Result<String, TemplateError> {
        match self {
            ChatTemplate::Named(n) => Ok(render_named(n, req)),
            ChatTemplate::Jinja(t) => t.render(req),
        }
    }

    /// A short name for logs: the fallback's name, or the template's origin.
    pub fn describe(&self) -> String {
        match self {
            ChatTemplate::Named(n) => format!("{n} (built in)"),
            ChatTemplate::Jinja(t) => t.origin.clone(),
        }
    }
}

#[derive(Serialize)]
struct Message<'a> {
    role: &'a str,
    /// Text (with image placeholders), or a list of `{"type": "image"}` / `{"type": "text",
    /// "text": …}` items for templates that iterate parts (the llava-hf processors').
    content: serde_json::Value,
}

/// The message's parts as the list form multimodal templates iterate.
fn parts(m: &crate::ChatMessage) -> serde_json::Value {
    m.parts
        .iter()
        .map(|p| match p {
            Part::Text { text } => serde_json::json!({"type": "text", "text": text}),
            Part::ImagePng { .. } => serde_json::json!({"type": "image"}),
        })
        .collect()
}

/// The text parts of a message, joined by newlines (images are not text).
fn text(m: &crate::ChatMessage) -> String {
    content(m, None)
}

/// The message's parts joined by newlines, each image as `image` when given, else left out.
fn content(m: &crate::ChatMessage, image: Option<&str>) -> String {
    m.parts
        .iter()
        .filter_map(|p| match p {
            Part::Text { text } => Some(text.as_str()),
            Part::ImagePng { .. } => image,
        })
        .collect::<Vec<_>>()
        .join("\n")
}

fn role(r: Role) -> &'static str {
    match r {
        Role::System => "system",
        Role::User => "user",
        Role::Assistant => "assistant",
    }
}

/// `strftime(fmt)` of the current UTC time for the codes chat templates use (`%d %m %Y %y %b
/// %B %a %A %H %M %S %j %%`); other codes are copied as written.
pub fn strftime_now(fmt: &str) -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs() as i64);
    strftime(fmt, secs)
}

/// [`strftime_now`] at `secs` since the Unix epoch (UTC).
pub fn strftime(fmt: &str, secs: i64) -> String {
    const MONTHS: [&str; 12] = [
        "January",
        "February",
        "March",
        "April",
        "May",
        "June",
        "July",
        "August",
        "September",
        "October",
        "November",
        "December",
    ];
    const DAYS: [&str; 7] = [
        "Thursday",
        "Friday",
        "Saturday",
        "Sunday",
        "Monday",
        "Tuesday",
        "Wednesday",
    ];
    let days = secs.div_euclid(86_400);
    let sod = secs.rem_euclid(86_400);
    // Civil date from days since 1970-01-01 (Howard Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    let leap = (y % 4 == 0 && y % 100 != 0) || y % 400 == 0;
    let cum = [0, 31, 59, 90, 120, 151, 181, 212, 243, 273, 304, 334];
    let yday = cum[(m - 1) as usize] + d + i64::from(leap && m > 2);
    let wd = DAYS[days.rem_euclid(7) as usize];
    let month = MONTHS[(m - 1) as usize];
    let mut out = String::new();
    let mut it = fmt.chars();
    while let Some(c) = it.next() {
        if c != '%' {
            out.push(c);
            continue;
        }
        match it.next() {
            Some('d') => out.push_str(&format!("{d:02}")),
            Some('m') => out.push_str(&format!("{m:02}")),
            Some('Y') => out.push_str(&y.to_string()),
            Some('y') => out.push_str(&format!("{:02}", y % 100)),
            Some('b') => out.push_str(&month[..3]),
            Some('B') => out.push_str(month),
            Some('a') => out.push_str(&wd[..3]),
            Some('A') => out.push_str(wd),
            Some('H') => out.push_str(&format!("{:02}", sod / 3600)),
            Some('M') => out.push_str(&format!("{:02}", sod / 60 % 60)),
            Some('S') => out.push_str(&format!("{:02}", sod % 60)),
            Some('j') => out.push_str(&format!("{yday:03}")),
            Some('%') => out.push('%'),
            Some(o) => {
                out.push('%');
                out.push(o);
            }
            None => out.push('%'),
        }
    }
    out
}

impl JinjaTemplate {
    pub fn new(source: String, origin: impl Into<String>, bos: &str, eos: &str) -> Self {
        Self {
            source,
            origin: origin.into(),
            bos_token: bos.into(),
            eos_token: eos.into(),
        }
    }

    fn err(&self, e: impl std::fmt::Display) -> TemplateError {
        TemplateError {
            origin: self.origin.clone(),
            detail: e.to_string(),
        }
    }

    /// Parses the template (without rendering it): a syntax error names the origin.
    pub fn check(&self) -> Result<(), TemplateError> {
        let env = environment();
        env.template_from_str(&self.source)
            .map(|_| ())
            .map_err(|e| self.err(describe(&e)))
    }

    pub fn render(&self, req: &ChatRequest) -> Result<String, TemplateError> {
        self.render_with_images(req, None)
    }

    /// [`Self::render`] with each image part written as `image` (a vision model's placeholder,
    /// LLaVA's `<image>`) where it stands in its message. A template that reads parts by their
    /// `type` (the llava-hf processors' templates) gets each message's content as that list and
    /// writes its own placeholders.
    pub fn render_with_images(
        &self,
        req: &ChatRequest,
        image: Option<&str>,
    ) -> Result<String, TemplateError> {
        let env = environment();
        let t = env
            .template_from_str(&self.source)
            .map_err(|e| self.err(describe(&e)))?;
        let listed = image.is_some()
            && (self.source.contains("['type']")
                || self.source.contains("\"type\"")
                || self.source.contains(".type"));
        let messages: Vec<Message> = req
            .messages
            .iter()
            .map(|m| Message {
                role: role(m.role),
                content: if listed {
                    parts(m)
                } else {
                    serde_json::Value::String(content(m, image))
                },
            })
            .collect();
        t.render(minijinja::context! {
            messages => messages,
            bos_token => self.bos_token,
            eos_token => self.eos_token,
            add_generation_prompt => true,
        })
        .map_err(|e| self.err(describe(&e)))
    }
}

/// The error's own message and, when it has one, the template line.
fn describe(e: &minijinja::Error) -> String {
    let mut s = match e.detail() {
        Some(d) => d.to_string(),
        None => e.kind().to_string(),
    };
    if let Some(line) = e.line() {
        s.push_str(&format!(" (template line {line})"));
    }
    s
}

/// An environment configured as transformers' `apply_chat_template` configures Jinja.
fn environment() -> minijinja::Environment<'static> {
    let mut env = minijinja::Environment::new();
    env.set_trim_blocks(true);
    env.set_lstrip_blocks(true);
    env.set_keep_trailing_newline(false);
    env.set_unknown_method_callback(minijinja_contrib::pycompat::unknown_method_callback);
    env.add_function(
        "raise_exception",
        |msg: String| -> Result<String, minijinja::Error> {
            Err(minijinja::Error::new(
                minijinja::ErrorKind::InvalidOperation,
                format!("the template raised: {msg}"),
            ))
        },
    );
    env.add_function("strftime_now", |fmt: String| strftime_now(&fmt));
    env
}

/// The `chat_template` of a Hugging Face `tokenizer_config.json` (a string, or a list of named
/// templates of which `default` is taken) with its `bos_token` / `eos_token`.
pub fn from_tokenizer_config(file: &Path) -> Result<JinjaTemplate, TemplateError> {
    let origin = format!("{}: chat_template", file.display());
    let err = |detail: String| TemplateError {
        origin: origin.clone(),
        detail,
    };
    let text = std::fs::read_to_string(file).map_err(|e| err(format!("cannot read: {e}")))?;
    let v: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| err(format!("not JSON: {e}")))?;
    let source = match &v["chat_template"] {
        serde_json::Value::String(s) => s.clone(),
        serde_json::Value::Array(list) => list
            .iter()
            .find(|t| t["name"] == "default")
            .or_else(|| list.first())
            .and_then(|t| t["template"].as_str())
            .map(str::to_string)
            .ok_or_else(|| err("a list of templates without a `default` one".into()))?,
        _ => return Err(err("no `chat_template` key".into())),
    };
    // A special token is a string or an AddedToken object with `content`.
    let token = |k: &str| match &v[k] {
        serde_json::Value::String(s) => s.clone(),
        o => o["content"].as_str().unwrap_or_default().to_string(),
    };
    let t = JinjaTemplate::new(
        source,
        origin.clone(),
        &token("bos_token"),
        &token("eos_token"),
    );
    t.check()?;
    Ok(t)
}

/// A `.jinja` file's template, with the model's special tokens.
pub fn from_jinja_file(file: &Path, bos: &str, eos: &str) -> Result<JinjaTemplate, TemplateError> {
    let source = std::fs::read_to_string(file).map_err(|e| TemplateError {
        origin: file.display().to_string(),
        detail: format!("cannot read: {e}"),
    })?;
    let t = JinjaTemplate::new(source, file.display().to_string(), bos, eos);
    t.check()?;
    Ok(t)
}

/// The prompt text for `req` under a hand-written template (`gemma3`, `llama3` or `plain`).
pub fn render_named(template: &str, req: &ChatRequest) -> String {
    if template == "plain" {
        return req
            .messages
            .iter()
            .map(text)
            .collect::<Vec<_>>()
            .join("\n\n");
    }
    if template == "llama3" {
        let mut out = String::new();
        for m in &req.messages {
            out.push_str(&format!(
                "<|start_header_id|>{}<|end_header_id|>\n\n{}<|eot_id|>",
                role(m.role),
                text(m)
            ));
        }
        out.push_str("<|start_header_id|>assistant<|end_header_id|>\n\n");
        return out;
    }
    let mut out = String::new();
    let mut system = String::new();
    for m in &req.messages {
        match m.role {
            Role::System => {
                system.push_str(&text(m));
                system.push_str("\n\n");
            }
            Role::User => {
                out.push_str("<start_of_turn>user\n");
                out.push_str(&std::mem::take(&mut system));
                out.push_str(&text(m));
                out.push_str("<end_of_turn>\n");
            }
            Role::Assistant => {
                out.push_str("<start_of_turn>model\n");
                out.push_str(&text(m));
                out.push_str("<end_of_turn>\n");
            }
        }
    }
    out.push_str("<start_of_turn>model\n");
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn strftime_matches_known_dates() {
        // 2024-07-26 00:00:00 UTC, a Friday, day 208.
        let t = 1_721_952_000;
        assert_eq!(strftime("%d %b %Y", t), "26 Jul 2024");
        assert_eq!(
            strftime("%A %B %d, %y %j %H:%M:%S %%", t + 3723),
            "Friday July 26, 24 208 01:02:03 %"
        );
        // 2000-02-29 (leap day), 1970-01-01.
        assert_eq!(strftime("%Y-%m-%d %a", 951_782_400), "2000-02-29 Tue");
        assert_eq!(strftime("%Y-%m-%d %a %q", 0), "1970-01-01 Thu %q");
    }
}
