//! What the local-model tests share: the DCoN answer schema they constrain decoding with, and the
//! check that an answer parses and uses only the allowed values.

/// `Action` from three DCoN actions, `Landmark` from two labels or empty.
pub fn dcon_schema() -> serde_json::Value {
    serde_json::json!({
        "type": "object",
        "properties": {
            "Reason": {"type": "string"},
            "Action": {"type": "string", "enum": ["Explore", "Approach", "Exit"]},
            "Landmark": {"type": "string", "enum": ["fridge", "doorway", ""]},
            "Flag": {"type": "boolean"}
        },
        "required": ["Reason", "Action", "Landmark", "Flag"]
    })
}

/// Panics unless `text` is a JSON answer within [`dcon_schema`].
pub fn assert_dcon_answer(text: &str) {
    let v: serde_json::Value =
        serde_json::from_str(text).unwrap_or_else(|e| panic!("not JSON ({e}): {text}"));
    assert!(
        ["Explore", "Approach", "Exit"].contains(&v["Action"].as_str().unwrap()),
        "{v}"
    );
    assert!(
        ["fridge", "doorway", ""].contains(&v["Landmark"].as_str().unwrap()),
        "{v}"
    );
    assert!(v["Flag"].is_boolean() && v["Reason"].is_string(), "{v}");
}
