//! `occtrack defaults`: the scenario as TOML with every setting's meaning and unit as a
//! comment above it, and the optional settings that are unset shown commented out.
//!
//! The comments are the settings' own documentation (the doc comments of the fields, which
//! rustdoc also shows), read through their JSON Schema (`schemars`), so the two cannot drift
//! apart; a test checks that every setting has one.

use std::fmt::Write as _;

use super::Scenario;

/// Example values of the optional settings that are unset by default (shown commented out).
const UNSET_EXAMPLES: [(&str, &str); 6] = [
    ("workspace.ceiling", "4.0"),
    ("sensor.rate_hz", "30.0"),
    ("cameras.rate_hz", "30.0"),
    ("trajectory.csv", "\"target.csv\""),
    ("team.positions", "[[0.0, 0.3, 1.0], [-0.26, -0.15, 2.0], [0.26, -0.15, 3.0]]"),
    ("communication.kill", "[{ quadrotor = 1, step = 100, restart = 150 }]"),
];

/// The schema of the scenario with every section inlined (no `$ref`s to follow).
fn schema() -> serde_json::Value {
    schemars::generate::SchemaSettings::default()
        .with(|s| s.inline_subschemas = true)
        .into_generator()
        .into_root_schema_for::<Scenario>()
        .to_value()
}

/// The fields of an object schema (an array of objects: its items'), in declaration order.
fn properties(schema: &serde_json::Value) -> Option<&serde_json::Map<String, serde_json::Value>> {
    let object = schema.get("items").unwrap_or(schema);
    object.get("properties")?.as_object()
}

/// A field's description, one paragraph per line; for a choice, its values.
fn description(schema: &serde_json::Value) -> Option<String> {
    let d = schema.get("description")?.as_str()?;
    let mut text =
        d.split("\n\n").map(|p| p.split_whitespace().collect::<Vec<_>>().join(" ")).collect::<Vec<_>>().join("\n");
    // A unit enum's values: `enum` directly, or one `const` per documented variant.
    let values: Vec<String> = match (schema.get("enum"), schema.get("oneOf")) {
        (Some(serde_json::Value::Array(v)), _) => v.iter().filter_map(|x| x.as_str()).map(str::to_owned).collect(),
        (_, Some(serde_json::Value::Array(v))) => v
            .iter()
            .flat_map(|x| match x.get("enum") {
                Some(serde_json::Value::Array(e)) => {
                    e.iter().filter_map(|y| y.as_str()).map(str::to_owned).collect::<Vec<_>>()
                }
                _ => x.get("const").and_then(|c| c.as_str()).map(str::to_owned).into_iter().collect(),
            })
            .collect(),
        _ => Vec::new(),
    };
    if !values.is_empty() {
        text.push_str(&format!(
            " One of: {}.",
            values.iter().map(|v| format!("\"{v}\"")).collect::<Vec<_>>().join(", ")
        ));
    }
    Some(text)
}

/// `text` as `# ` comment lines of at most `width` characters.
fn comment(text: &str, width: usize) -> String {
    let mut out = String::new();
    for paragraph in text.lines() {
        let mut line = String::from("#");
        for word in paragraph.split_whitespace() {
            if line.chars().count() + 1 + word.chars().count() > width && line.len() > 1 {
                out.push_str(&line);
                out.push('\n');
                line = String::from("#");
            }
            line.push(' ');
            line.push_str(word);
        }
        out.push_str(&line);
        out.push('\n');
    }
    out
}

impl Scenario {
    /// Every dotted setting key with its documentation (the field's doc comment), in the order
    /// of `occtrack defaults`; the list entries' fields as `cameras.position`.
    pub fn setting_docs() -> Vec<(String, String)> {
        let schema = schema();
        let mut out = Vec::new();
        for (section, s) in properties(&schema).into_iter().flatten() {
            for (key, f) in properties(s).into_iter().flatten() {
                out.push((format!("{section}.{key}"), description(f).unwrap_or_default()));
                if let Some(inner) = f.get("items").and_then(|i| i.get("properties")).and_then(|p| p.as_object()) {
                    for (k, g) in inner {
                        out.push((format!("{section}.{key}.{k}"), description(g).unwrap_or_default()));
                    }
                }
            }
        }
        out
    }

    /// This scenario as TOML (it parses back to the same scenario) with a comment above every
    /// setting saying what it means and its unit, and the optional settings that are unset
    /// commented out with an example value at the end of their section.
    pub fn to_commented_toml(&self) -> String {
        let schema = schema();
        let sections = properties(&schema);
        let field =
            |section: &str, key: &str| sections.and_then(|s| s.get(section)).and_then(|s| properties(s)?.get(key));
        let mut out = String::from(
            "# An occtrack scenario: every setting with its default (docs/MODEL.md gives each one's\n\
             # derivation). Give only what you change: a missing setting keeps its default.\n",
        );
        // The plain TOML is in the order the settings are declared; each line gets its comment.
        let plain = self.to_toml_string();
        let mut section = String::new();
        let mut seen: Vec<String> = Vec::new();
        let close = |out: &mut String, section: &str, seen: &[String]| {
            for (key, f) in sections.and_then(|s| s.get(section)).and_then(properties).into_iter().flatten() {
                if !seen.iter().any(|k| k == key) {
                    let dotted = format!("{section}.{key}");
                    let e = UNSET_EXAMPLES.iter().find(|(k, _)| *k == dotted).map_or("…", |(_, e)| *e);
                    out.push_str(&comment(&description(f).unwrap_or_default(), 96));
                    let _ = writeln!(out, "# {key} = {e}   (unset)");
                }
            }
        };
        for line in plain.lines() {
            let header = line.trim_start_matches('[').trim_end_matches(']');
            if line.starts_with('[') {
                close(&mut out, &section, &seen);
                let repeated = line.starts_with("[[") && header == section;
                section = header.to_owned();
                seen.clear();
                out.push('\n');
                if !repeated && let Some(d) = sections.and_then(|s| s.get(header)).and_then(description) {
                    out.push_str(&comment(&d, 96));
                }
                let _ = writeln!(out, "{line}");
            } else if let Some((key, value)) = line.split_once(" = ") {
                seen.push(key.to_owned());
                if let Some(d) = field(&section, key).and_then(description) {
                    out.push_str(&comment(&d, 96));
                }
                let _ = writeln!(out, "{line}");
                let dotted = format!("{section}.{key}");
                if value == "[]"
                    && let Some((_, e)) = UNSET_EXAMPLES.iter().find(|(k, _)| *k == dotted)
                {
                    let _ = writeln!(out, "# for example: {key} = {e}");
                }
            } else if !line.trim().is_empty() {
                let _ = writeln!(out, "{line}");
            }
        }
        close(&mut out, &section, &seen);
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_setting_is_documented_and_the_commented_defaults_parse_back() {
        let docs = Scenario::setting_docs();
        // Every scalar key of --set is among them, and none lacks its documentation.
        for key in Scenario::setting_keys() {
            assert!(docs.iter().any(|(k, _)| *k == key), "{key} is not in the schema");
        }
        for (key, d) in &docs {
            assert!(d.len() > 10, "{key} has no documentation ({d:?})");
        }
        let text = Scenario::default().to_commented_toml();
        assert_eq!(Scenario::from_toml_str(&text, None).unwrap(), Scenario::default());
        // A comment above a setting, the unset ones commented out with an example that
        // parses when uncommented.
        assert!(text.contains("# and `image_px`).\nfov_x_deg = 50.0\n"), "{text}");
        assert!(text.contains("# ceiling = 4.0   (unset)"), "{text}");
        assert!(text.contains("# csv = \"target.csv\"   (unset)"), "{text}");
        assert!(text.contains("[[cameras]]\n"), "{text}");
        // A choice lists its values.
        assert!(text.contains(r#"One of: "figure-eight", "spiral", "random-walk", "csv"."#), "{text}");
        let uncommented = text.replace("# ceiling = 4.0   (unset)", "ceiling = 4.0");
        assert_eq!(Scenario::from_toml_str(&uncommented, None).unwrap().workspace.ceiling, Some(4.0));
        let with_positions = text.replace(
            &format!("# positions = {}   (unset)", UNSET_EXAMPLES[4].1),
            &format!("positions = {}", UNSET_EXAMPLES[4].1),
        );
        assert_eq!(Scenario::from_toml_str(&with_positions, None).unwrap().team.positions.unwrap().len(), 3);
    }
}
