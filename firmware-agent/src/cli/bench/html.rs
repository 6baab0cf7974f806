//! The report as one self-contained `index.html`: `report.md` through pulldown-cmark (tables on),
//! every picture it names inlined as a `data:image/png;base64` URI, the style inline, so the file
//! opens offline and can be mailed or archived alone.
//!
//! A small inline script marks `<html data-images="LOADED/TOTAL">` once the page has loaded:
//! `scripts/check-report-html` reads it from a real headless browser's DOM (every picture
//! decoded) beside a screenshot.

use anyhow::{Context, Result};
use base64::Engine as _;
use pulldown_cmark::{html, CowStr, Event, Options, Parser, Tag};
use std::path::Path;

const STYLE: &str = "body{font-family:'DejaVu Sans',Arial,sans-serif;max-width:1180px;margin:24px auto;padding:0 16px;color:#1d1d1d}\
table{border-collapse:collapse;margin:12px 0;font-size:13px}\
th,td{border:1px solid #c9c9c9;padding:4px 8px;text-align:left}\
th{background:#eef2f7}tr:nth-child(even) td{background:#fafafa}\
img{max-width:100%;border:1px solid #ddd;margin:8px 0}\
code{background:#f3f3f3;padding:1px 4px}";

const CHECK: &str = "window.addEventListener('load',function(){var i=document.images,k=0;\
for(var j=0;j<i.length;j++){if(i[j].complete&&i[j].naturalWidth>0){k++;}}\
document.documentElement.setAttribute('data-images',k+'/'+i.length);});";

/// `markdown` as a standalone page titled `title`; pictures named relative to `dir` are inlined.
pub fn page(title: &str, markdown: &str, dir: &Path) -> Result<String> {
    let mut opts = Options::empty();
    opts.insert(Options::ENABLE_TABLES);
    let mut events = Vec::new();
    for ev in Parser::new_ext(markdown, opts) {
        events.push(match ev {
            Event::Start(Tag::Image {
                link_type,
                dest_url,
                title,
                id,
            }) => Event::Start(Tag::Image {
                link_type,
                dest_url: inline(&dest_url, dir)?,
                title,
                id,
            }),
            other => other,
        });
    }
    let mut body = String::new();
    html::push_html(&mut body, events.into_iter());
    Ok(format!(
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>{}</title>\n<style>{STYLE}</style>\n<script>{CHECK}</script>\n</head>\n<body>\n{body}</body>\n</html>\n",
        escape(title)
    ))
}

/// A relative PNG path as a data URI; anything else (already a URI) as it is.
fn inline(url: &str, dir: &Path) -> Result<CowStr<'static>> {
    if url.contains(':') || !url.ends_with(".png") {
        return Ok(CowStr::from(url.to_string()));
    }
    let file = dir.join(url);
    let bytes = std::fs::read(&file)
        .with_context(|| format!("cannot inline picture {}", file.display()))?;
    let b64 = base64::engine::general_purpose::STANDARD.encode(bytes);
    Ok(CowStr::from(format!("data:image/png;base64,{b64}")))
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tables_render_and_pictures_are_inlined() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("a.png"), b"\x89PNG fake").unwrap();
        let md = "# R <1>\n\n| | SR |\n|---|---|\n| heuristic | 0.5 |\n\n![bars](a.png)\n";
        let html = page("R <1>", md, dir.path()).unwrap();
        assert!(
            html.contains("<table>") && html.contains("<td>heuristic</td>"),
            "{html}"
        );
        assert!(html.contains("<title>R &lt;1&gt;</title>"));
        let b64 = base64::engine::general_purpose::STANDARD.encode(b"\x89PNG fake");
        assert!(html.contains(&format!("src=\"data:image/png;base64,{b64}\"")));
        assert!(
            !html.contains("a.png"),
            "no reference to a file beside the page"
        );
        let e = page("r", "![x](missing.png)", dir.path()).unwrap_err();
        assert!(format!("{e:#}").contains("missing.png"), "{e:#}");
    }
}
