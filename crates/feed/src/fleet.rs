//! `GET /api/fleet`: the fleet table of the newest summary.json the folder holds (a replay's, or the
//! daemon's last report): each truck's line of the summary (`trucks[]`: samples, rack/pitch/roll events,
//! DFC, payload against the 10/10/20 policy, MLR residuals, frame fatigue) and the fleet's payload
//! figures, for the dashboard's truck table (docs/FEED.md, docs/OUTPUTS.md "summary.json").
//!
//! As for the frame fatigue (crate::fatigue), the figures are the summary's own text, copied.

use crate::fatigue::{elements, members, NotSummaryShaped};

/// The answer before any summary: `available` false and why.
pub fn unavailable(reason: &str) -> String {
    serde_json::json!({"available": false, "reason": reason, "fleet_payload": null, "trucks": []})
        .to_string()
}

/// The answer for the text of a summary.json.
pub fn from_summary(text: &str) -> Result<String, NotSummaryShaped> {
    serde_json::from_str::<serde::de::IgnoredAny>(text)
        .map_err(|e| NotSummaryShaped(e.to_string()))?;
    let top = members(text, 0..text.len()).ok_or("not a JSON object")?;
    let at = |k: &str| {
        top.iter()
            .find(|(key, _)| key == k)
            .map(|(_, r)| r.clone())
            .ok_or_else(|| NotSummaryShaped(format!("no `{k}`")))
    };
    let trucks_at = at("trucks")?;
    if elements(text, trucks_at.clone()).is_none() {
        return Err("`trucks` is not an array".into());
    }
    let payload = &text[at("fleet_payload")?];
    Ok(format!(
        "{{\"available\":true,\"reason\":null,\"fleet_payload\":{payload},\"trucks\":{}}}",
        &text[trucks_at]
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_trucks_are_the_summarys_text() {
        let summary = r#"{"rows": 3, "fleet_payload": {"cycles": 2, "mean_payload_ratio": 1.0000000000000002},
            "trucks": [{"truck": "HT101", "samples": 11186, "dfc": {"max": 2.384622573852539}}]}"#;
        let v: serde_json::Value = serde_json::from_str(&from_summary(summary).unwrap()).unwrap();
        assert_eq!(v["available"], true);
        assert_eq!(v["trucks"][0]["truck"], "HT101");
        let text = from_summary(summary).unwrap();
        assert!(text.contains("1.0000000000000002") && text.contains("2.384622573852539"));
        for bad in [
            "[]",
            r#"{"trucks": []}"#,
            r#"{"trucks": {}, "fleet_payload": null}"#,
            "{",
        ] {
            assert!(from_summary(bad).is_err(), "{bad}");
        }
    }
}
