//! Grammar-constrained decoding of a flat JSON object, from the subset of JSON Schema the DCoN
//! answer uses: an object whose properties (in order) are strings (free, up to a token budget),
//! strings from an `enum`, or booleans.
//!
//! The answer is decoded segment by segment: the JSON punctuation and keys are forced tokens; a
//! free string may use any token whose text holds no `"`, `\` or control character (a vocabulary
//! mask computed once per tokenizer), and ends when the model picks the closing quote or the budget
//! runs out; an enumerated value follows a trie of the options' tokenizations, so only tokens that
//! continue some option are allowed. The output therefore always parses and always names one of
//! the allowed values.

use serde_json::Value;

/// One piece of the answer.
#[derive(Debug, Clone, PartialEq)]
pub enum Segment {
    /// Text emitted as is.
    Literal(String),
    /// A JSON string body of at most `max_tokens` tokens (the quotes are literals around it).
    FreeString { max_tokens: usize },
    /// One of these texts.
    Choice(Vec<String>),
}

/// The segments of an answer matching `schema`, or why the schema is outside the subset.
pub fn segments(schema: &Value, free_tokens: usize) -> Result<Vec<Segment>, String> {
    let props = schema
        .get("properties")
        .and_then(Value::as_object)
        .ok_or("the schema has no `properties` object")?;
    // serde_json keeps insertion order only with `preserve_order`; `required` gives the order.
    let order: Vec<&str> = match schema.get("required").and_then(Value::as_array) {
        Some(r) => r.iter().filter_map(Value::as_str).collect(),
        None => props.keys().map(String::as_str).collect(),
    };
    let mut out = Vec::new();
    let mut lit = String::from("{");
    for (i, key) in order.iter().enumerate() {
        let p = props
            .get(*key)
            .ok_or_else(|| format!("`required` names {key}, which `properties` lacks"))?;
        if i > 0 {
            lit.push_str(", ");
        }
        lit.push_str(&serde_json::to_string(key).map_err(|e| e.to_string())?);
        lit.push_str(": ");
        let ty = p.get("type").and_then(Value::as_str).unwrap_or("string");
        match (ty, p.get("enum").and_then(Value::as_array)) {
            ("string", Some(values)) => {
                lit.push('"');
                out.push(Segment::Literal(std::mem::take(&mut lit)));
                let vals: Vec<String> = values
                    .iter()
                    .filter_map(Value::as_str)
                    .map(escape)
                    .collect();
                if vals.is_empty() {
                    return Err(format!("property {key}: empty enum"));
                }
                out.push(Segment::Choice(vals));
                lit.push('"');
            }
            ("string", None) => {
                lit.push('"');
                out.push(Segment::Literal(std::mem::take(&mut lit)));
                out.push(Segment::FreeString {
                    max_tokens: free_tokens,
                });
                lit.push('"');
            }
            ("boolean", _) => {
                out.push(Segment::Literal(std::mem::take(&mut lit)));
                out.push(Segment::Choice(vec!["true".into(), "false".into()]));
            }
            (other, _) => return Err(format!("property {key}: type {other} is not supported")),
        }
    }
    lit.push('}');
    out.push(Segment::Literal(lit));
    Ok(out
        .into_iter()
        .filter(|s| s != &Segment::Literal(String::new()))
        .collect())
}

/// A JSON string body (without quotes).
pub(crate) fn escape(s: &str) -> String {
    let q = serde_json::to_string(s).unwrap_or_default();
    q[1..q.len().saturating_sub(1)].to_string()
}

/// Whether a token's text may appear inside a free JSON string.
pub fn free_string_token(piece: &str) -> bool {
    !piece.is_empty()
        && !piece
            .chars()
            .any(|c| c == '"' || c == '\\' || c.is_control())
}

/// A trie over token sequences.
#[derive(Debug, Default, Clone)]
pub struct Trie {
    children: Vec<(u32, Trie)>,
    /// An option ends here.
    pub terminal: bool,
}

impl Trie {
    pub fn build(options: &[Vec<u32>]) -> Trie {
        let mut root = Trie::default();
        for o in options {
            let mut node = &mut root;
            for &t in o {
                let i = match node.children.iter().position(|(c, _)| *c == t) {
                    Some(i) => i,
                    None => {
                        node.children.push((t, Trie::default()));
                        node.children.len() - 1
                    }
                };
                node = &mut node.children[i].1;
            }
            node.terminal = true;
        }
        root
    }

    pub fn next(&self) -> impl Iterator<Item = u32> + '_ {
        self.children.iter().map(|(t, _)| *t)
    }

    pub fn child(&self, t: u32) -> Option<&Trie> {
        self.children.iter().find(|(c, _)| *c == t).map(|(_, n)| n)
    }

    pub fn is_leaf(&self) -> bool {
        self.children.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dcon_schema_becomes_forced_json_with_choices() {
        let schema = serde_json::json!({
            "type": "object",
            "properties": {
                "Reason": {"type": "string"},
                "Action": {"type": "string", "enum": ["Explore", "Approach"]},
                "Landmark": {"type": "string", "enum": ["sofa", "doorway", ""]},
                "Flag": {"type": "boolean"}
            },
            "required": ["Reason", "Action", "Landmark", "Flag"]
        });
        let s = segments(&schema, 24).unwrap();
        assert_eq!(
            s,
            vec![
                Segment::Literal("{\"Reason\": \"".into()),
                Segment::FreeString { max_tokens: 24 },
                Segment::Literal("\", \"Action\": \"".into()),
                Segment::Choice(vec!["Explore".into(), "Approach".into()]),
                Segment::Literal("\", \"Landmark\": \"".into()),
                Segment::Choice(vec!["sofa".into(), "doorway".into(), "".into()]),
                Segment::Literal("\", \"Flag\": ".into()),
                Segment::Choice(vec!["true".into(), "false".into()]),
                Segment::Literal("}".into()),
            ]
        );
    }

    #[test]
    fn unsupported_schemas_are_named() {
        let e = segments(
            &serde_json::json!({"properties": {"n": {"type": "number"}}}),
            8,
        )
        .unwrap_err();
        assert!(e.contains("number"), "{e}");
        assert!(segments(&serde_json::json!({}), 8).is_err());
    }

    #[test]
    fn trie_follows_options() {
        let t = Trie::build(&[vec![1, 2], vec![1, 3], vec![4]]);
        assert_eq!(t.next().collect::<Vec<_>>(), vec![1, 4]);
        let n = t.child(1).unwrap();
        assert!(!n.terminal);
        assert_eq!(n.next().collect::<Vec<_>>(), vec![2, 3]);
        assert!(n.child(2).unwrap().terminal && n.child(2).unwrap().is_leaf());
        assert!(t.child(4).unwrap().terminal);
    }

    #[test]
    fn free_string_tokens_exclude_quotes_and_control() {
        assert!(free_string_token(" the sofa"));
        assert!(!free_string_token("\","));
        assert!(!free_string_token("a\\n"));
        assert!(!free_string_token("\n"));
        assert!(!free_string_token(""));
    }
}
