//! `GET /api/fatigue`: how fast the trucks use up their frames (issue #35), from the newest summary.json
//! the folder holds (a replay's, or the daemon's last report): each truck's frame damage to date and the
//! segments that use up frames fastest, with the S-N curve the damage is on (docs/FEED.md, docs/OUTPUTS.md
//! "Frame fatigue").
//!
//! The figures are summary.json's own text, copied, not parsed and printed again: serde_json's default
//! float parser may be one unit in the last place off, and the feed must give the summary's values.
//! Memory: the answer (a few KiB per truck and ranked segment), built once per summary.

use std::ops::Range;
use std::path::{Path, PathBuf};

/// A summary.json larger than this is not read (the daemon's and a replay's are tens of KiB to a few
/// MiB: every segment's figures).
pub const MAX_SUMMARY_BYTES: u64 = 64 << 20;

/// Why summary.json gives no frame fatigue.
#[derive(Debug, thiserror::Error)]
pub enum FatigueError {
    #[error("{}: {source}", path.display())]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{}: {bytes} bytes, more than {max}: frame fatigue not served", path.display())]
    TooLarge { path: PathBuf, bytes: u64, max: u64 },
    #[error("{}: not a summary ({why})", path.display())]
    NotASummary { path: PathBuf, why: String },
}

/// What in a summary.json's text is not as a summary has it (a key missing, a value of another shape).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct NotSummaryShaped(pub String);

impl From<&str> for NotSummaryShaped {
    fn from(why: &str) -> Self {
        NotSummaryShaped(why.to_string())
    }
}

/// The answer before any summary, or when it has none: `available` false and why.
pub fn unavailable(reason: &str) -> String {
    serde_json::json!({
        "available": false,
        "reason": reason,
        "curve": null,
        "fleet": null,
        "trucks": [],
        "segments": [],
    })
    .to_string()
}

/// The text of `out/summary.json` (at most [`MAX_SUMMARY_BYTES`]); None when there is none (yet).
pub fn read_summary(out: &Path) -> Result<Option<String>, FatigueError> {
    use std::io::Read;
    let path = out.join("summary.json");
    let read = |source| FatigueError::Read {
        path: path.clone(),
        source,
    };
    let file = match haulmon_engine::durable::open_regular(&path) {
        Ok(f) => f,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(read(e)),
    };
    let bytes = file.metadata().map_err(read)?.len();
    if bytes > MAX_SUMMARY_BYTES {
        return Err(FatigueError::TooLarge {
            path,
            bytes,
            max: MAX_SUMMARY_BYTES,
        });
    }
    let mut text = String::new();
    file.take(MAX_SUMMARY_BYTES)
        .read_to_string(&mut text)
        .map_err(read)?;
    Ok(Some(text))
}

/// The answer for the text of a summary.json.
pub fn from_summary(text: &str) -> Result<String, NotSummaryShaped> {
    // Valid JSON first: the scanner below walks text that serde_json has accepted.
    serde_json::from_str::<serde::de::IgnoredAny>(text)
        .map_err(|e| NotSummaryShaped(e.to_string()))?;
    let top = members(text, 0..text.len()).ok_or("not a JSON object")?;
    let get = |m: &[(String, Range<usize>)], k: &str| {
        m.iter()
            .find(|(key, _)| key == k)
            .map(|(_, r)| text[r.clone()].to_string())
    };
    let fleet_text = get(&top, "frame_fatigue").ok_or("no `frame_fatigue`")?;
    if fleet_text == "null" {
        return Ok(unavailable("frame_fatigue.enabled = false"));
    }
    let fleet_at = top
        .iter()
        .find(|(k, _)| k == "frame_fatigue")
        .map(|(_, r)| r.clone())
        .ok_or("no `frame_fatigue`")?;
    let fleet = members(text, fleet_at).ok_or("`frame_fatigue` is not an object")?;
    let pick = |m: &[(String, Range<usize>)], keys: &[&str]| -> Result<String, NotSummaryShaped> {
        let mut out = String::from("{");
        for (i, k) in keys.iter().enumerate() {
            let v = get(m, k).ok_or_else(|| NotSummaryShaped(format!("no `{k}`")))?;
            if i > 0 {
                out.push(',');
            }
            out.push_str(&format!("\"{k}\":{v}"));
        }
        out.push('}');
        Ok(out)
    };
    let curve = pick(
        &fleet,
        &[
            "slope_m",
            "reference_range_kpa",
            "reference_cycles",
            "min_range_kpa",
        ],
    )?;
    let fleet_out = pick(
        &fleet,
        &[
            "damage_to_date",
            "on_segments",
            "off_segments",
            "sequence_ends",
            "spikes_left_out",
            "segments_ranked",
            "min_passes",
        ],
    )?;
    let mut trucks = Vec::new();
    let trucks_at = top
        .iter()
        .find(|(k, _)| k == "trucks")
        .map(|(_, r)| r.clone())
        .ok_or("no `trucks`")?;
    for t in elements(text, trucks_at).ok_or("`trucks` is not an array")? {
        let truck = members(text, t).ok_or("a truck is not an object")?;
        let Some(f_at) = truck
            .iter()
            .find(|(k, _)| k == "frame_fatigue")
            .map(|(_, r)| r.clone())
        else {
            continue;
        };
        let Some(f) = members(text, f_at) else {
            continue; // null: no frame fatigue for this truck
        };
        let head = pick(&truck, &["truck", "model", "last_sample"])?;
        let damage = pick(&f, &["damage_to_date", "rack", "pitch", "roll", "cycles"])?;
        // Two objects of distinct keys, joined: `{"truck":…,"last_sample":…,"damage_to_date":…}`.
        trucks.push(format!(
            "{},{}",
            head.strip_suffix('}').unwrap_or(&head),
            damage.strip_prefix('{').unwrap_or(&damage)
        ));
    }
    let segments = get(&top, "frame_fatigue_segments").ok_or("no `frame_fatigue_segments`")?;
    Ok(format!(
        "{{\"available\":true,\"reason\":null,\"curve\":{curve},\"fleet\":{fleet_out},\
         \"trucks\":[{}],\"segments\":{segments}}}",
        trucks.join(",")
    ))
}

fn skip_ws(b: &[u8], mut i: usize) -> usize {
    while b.get(i).is_some_and(u8::is_ascii_whitespace) {
        i += 1;
    }
    i
}

/// The end of the string that starts at `b[i]` (a `"`), past its closing quote.
fn string_end(b: &[u8], mut i: usize) -> Option<usize> {
    i += 1;
    loop {
        match b.get(i)? {
            b'\\' => i += 2,
            b'"' => return Some(i + 1),
            _ => i += 1,
        }
    }
}

/// The end of the JSON value that starts at or after `i` (whitespace skipped).
fn value_end(b: &[u8], i: usize) -> Option<usize> {
    let mut i = skip_ws(b, i);
    match b.get(i)? {
        b'"' => string_end(b, i),
        b'{' | b'[' => {
            let mut depth = 0usize;
            loop {
                match b.get(i)? {
                    b'"' => {
                        i = string_end(b, i)?;
                        continue;
                    }
                    b'{' | b'[' => depth += 1,
                    b'}' | b']' => {
                        depth -= 1;
                        if depth == 0 {
                            return Some(i + 1);
                        }
                    }
                    _ => {}
                }
                i += 1;
            }
        }
        _ => {
            while b
                .get(i)
                .is_some_and(|c| !matches!(c, b',' | b'}' | b']') && !c.is_ascii_whitespace())
            {
                i += 1;
            }
            Some(i)
        }
    }
}

/// The members of the object at `at` in `text` (valid JSON): each key and its value's byte range. None
/// when the value is not an object.
pub(crate) fn members(text: &str, at: Range<usize>) -> Option<Vec<(String, Range<usize>)>> {
    let b = &text.as_bytes()[..at.end];
    let mut i = skip_ws(b, at.start);
    if b.get(i) != Some(&b'{') {
        return None;
    }
    let mut out = Vec::new();
    i = skip_ws(b, i + 1);
    if b.get(i) == Some(&b'}') {
        return Some(out);
    }
    loop {
        let key_end = string_end(b, i)?;
        let key: String = serde_json::from_str(&text[i..key_end]).ok()?;
        i = skip_ws(b, key_end);
        if b.get(i) != Some(&b':') {
            return None;
        }
        let start = skip_ws(b, i + 1);
        let end = value_end(b, start)?;
        out.push((key, start..end));
        i = skip_ws(b, end);
        match b.get(i)? {
            b',' => i = skip_ws(b, i + 1),
            b'}' => return Some(out),
            _ => return None,
        }
    }
}

/// The elements of the array at `at` in `text` (valid JSON): each one's byte range.
pub(crate) fn elements(text: &str, at: Range<usize>) -> Option<Vec<Range<usize>>> {
    let b = &text.as_bytes()[..at.end];
    let mut i = skip_ws(b, at.start);
    if b.get(i) != Some(&b'[') {
        return None;
    }
    let mut out = Vec::new();
    i = skip_ws(b, i + 1);
    if b.get(i) == Some(&b']') {
        return Some(out);
    }
    loop {
        let start = skip_ws(b, i);
        let end = value_end(b, start)?;
        out.push(start..end);
        i = skip_ws(b, end);
        match b.get(i)? {
            b',' => i += 1,
            b']' => return Some(out),
            _ => return None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The answer carries the summary's own figures, digit for digit (numbers that serde_json's
    /// default parser would read one unit in the last place off included), keys with escapes and
    /// nested values walked right; no frame fatigue and a bad summary are said as such.
    #[test]
    fn the_summary_figures_are_copied_digit_for_digit() {
        let summary = r#"{"site":"K\"UC","frame_fatigue":{"slope_m":3.0,"reference_range_kpa":17000.0,
            "reference_cycles":2000000.0,"min_range_kpa":1000.0,"damage_to_date":0.00015500694404053274,
            "on_segments":1.1322087984783419e-4,"off_segments":0.0,"sequence_ends":4.1786064192698665e-05,
            "spikes_left_out":0,"segments_ranked":2,"min_passes":20,"segments":[{"segment":0}]},
            "frame_fatigue_segments":[{"segment":15,"route":"o]re","index":15,"passes":70,
            "damage":3.312532850551835e-06,"damage_per_pass":4.732189786502622e-08,"vs_network":2.5}],
            "trucks":[{"truck":"HT101","model":"793B","samples":5,"last_sample":"2019-07-02T00:00:00.000Z",
            "torsion":{"a":[1,{"b":"}"}]},"frame_fatigue":{"damage_to_date":5.4623058420691755e-05,
            "rack":8.214474058264005e-07,"pitch":4.958697938208391e-05,"roll":4.214631632781444e-06,
            "cycles":5353.5,"per_day":[]}},{"truck":"HT9","model":"793C","last_sample":null,
            "frame_fatigue":null}]}"#;
        let out = from_summary(summary).unwrap();
        let v: serde_json::Value = serde_json::from_str(&out).unwrap();
        assert_eq!(v["available"], true);
        assert!(
            out.contains("\"damage_to_date\":0.00015500694404053274"),
            "{out}"
        );
        assert!(
            out.contains("\"damage_per_pass\":4.732189786502622e-08"),
            "{out}"
        );
        assert!(out.contains("\"pitch\":4.958697938208391e-05"), "{out}");
        assert_eq!(v["trucks"].as_array().unwrap().len(), 1);
        assert_eq!(v["trucks"][0]["truck"], "HT101");
        assert_eq!(v["trucks"][0]["last_sample"], "2019-07-02T00:00:00.000Z");
        assert_eq!(v["segments"][0]["route"], "o]re");
        assert_eq!(v["curve"]["slope_m"], 3.0);
        assert!(v["fleet"].get("segments").is_none());
        let off = from_summary(r#"{"frame_fatigue":null,"trucks":[]}"#).unwrap();
        let off: serde_json::Value = serde_json::from_str(&off).unwrap();
        assert_eq!(
            (off["available"].clone(), off["reason"].clone()),
            (false.into(), "frame_fatigue.enabled = false".into())
        );
        assert!(from_summary("[]").is_err());
        assert!(from_summary("{\"frame_fatigue\": {").is_err());
        assert!(from_summary("{}").is_err());
    }
}
