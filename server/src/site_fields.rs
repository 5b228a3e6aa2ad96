//! Fields of a site file that Tofu does not know survive its rewrites.
//!
//! DESIGN.md's interfaces are extended compatibly: another tool may add fields to a site file
//! (an anchor's `mac` or `label`, a floor plan's scale, a field of its own at the top), and
//! Tofu reads such a file. When Tofu writes the site back (`tofu calibrate … --out` the same
//! file, `GET /api/v1/site` after a `PUT`), those fields are kept: the site Tofu computed is
//! laid over the JSON it was given.

use serde_json::Value;

/// The JSON of a site file's text, a byte-order mark skipped (as `Site::from_json` does).
pub fn given_json(text: &str) -> Result<Value, serde_json::Error> {
    serde_json::from_str(text.strip_prefix('\u{feff}').unwrap_or(text))
}

/// `computed` (a site as Tofu serialises it) with every field of `given` (the JSON it was
/// read from) that `computed` lacks, at any depth. Objects are merged key by key; the
/// `anchors` list element by element, matched by `id` (an anchor Tofu dropped stays
/// dropped, and one it added has only its own fields). Where both have a value, Tofu's wins.
pub fn keep_unknown_fields(given: &Value, computed: Value) -> Value {
    merge(given, computed, false)
}

fn merge(given: &Value, computed: Value, is_anchor_list: bool) -> Value {
    match (given, computed) {
        (Value::Object(g), Value::Object(mut c)) => {
            for (k, gv) in g {
                match c.remove(k) {
                    Some(cv) => {
                        let merged = merge(gv, cv, k == "anchors");
                        c.insert(k.clone(), merged);
                    }
                    None => {
                        c.insert(k.clone(), gv.clone());
                    }
                }
            }
            Value::Object(c)
        }
        (Value::Array(g), Value::Array(c)) if is_anchor_list => Value::Array(
            c.into_iter()
                .map(|a| {
                    let id = a.get("id").cloned();
                    match g
                        .iter()
                        .find(|x| id.is_some() && x.get("id") == id.as_ref())
                    {
                        Some(ga) => merge(ga, a, false),
                        None => a,
                    }
                })
                .collect(),
        ),
        (_, c) => c,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn unknown_fields_are_kept_and_known_ones_take_the_new_value() {
        let given = json!({
            "name": "old", "extra": {"a": 1},
            "frame": {"rotation_deg": 0, "extra": true},
            "anchors": [
                {"id": "A1", "x": 0, "y": 0, "mac": "aa:bb"},
                {"id": "A2", "x": 1, "y": 0, "label": "gone"}
            ],
            "floorplan": {"image": "f.png", "px_per_m": 20}
        });
        let computed = json!({
            "name": "new",
            "frame": {"rotation_deg": 5},
            "anchors": [{"id": "A1", "x": 0, "y": 0, "bias_m": 0.4}, {"id": "A3", "x": 2, "y": 2}],
            "floorplan": {"image": "f.png"}
        });
        let out = keep_unknown_fields(&given, computed);
        assert_eq!(
            out,
            json!({
                "name": "new", "extra": {"a": 1},
                "frame": {"rotation_deg": 5, "extra": true},
                "anchors": [
                    {"id": "A1", "x": 0, "y": 0, "bias_m": 0.4, "mac": "aa:bb"},
                    {"id": "A3", "x": 2, "y": 2}
                ],
                "floorplan": {"image": "f.png", "px_per_m": 20}
            })
        );
    }
}
