//! Rules for names people and configs give: site and equipment ids, who acted. They end up in record
//! ids, URL paths, audit trails and terminal tables, where a control character, an invisible one or one
//! that reorders the text hides or disguises what is there.

/// Characters that print as nothing or reorder what follows (Unicode format characters, the line and
/// paragraph separators, fillers, variation selectors, tags): in an audit trail they hide or disguise
/// who acted (found from outside: U+202E and U+200B were taken, and the history printed an invisible
/// actor).
pub fn invisible(c: char) -> bool {
    matches!(
        c,
        '\u{00AD}'
            | '\u{034F}'
            | '\u{061C}'
            | '\u{115F}'
            | '\u{1160}'
            | '\u{17B4}'
            | '\u{17B5}'
            | '\u{180B}'..='\u{180F}'
            | '\u{200B}'..='\u{200F}'
            | '\u{2028}'..='\u{202E}'
            | '\u{2060}'..='\u{206F}'
            | '\u{3164}'
            | '\u{FE00}'..='\u{FE0F}'
            | '\u{FEFF}'
            | '\u{FFA0}'
            | '\u{FFF0}'..='\u{FFFB}'
            | '\u{1D173}'..='\u{1D17A}'
            | '\u{E0000}'..='\u{E0FFF}'
    )
}

/// The longest site or equipment id, bytes.
pub const MAX_NAME_BYTES: usize = 64;

/// Why `name` cannot be a site or equipment id, if it cannot: it is part of every alert and incident id
/// (`{site}-{truck}-…`), and so of `/api/incidents/ID` paths, so it has 1 to [`MAX_NAME_BYTES`] bytes,
/// no `/`, no control or invisible character, and no space at either end. Letters of any script are
/// fine (`CAMIÓN1`).
pub fn name_problem(name: &str) -> Option<String> {
    if name.is_empty() || name.len() > MAX_NAME_BYTES {
        return Some(format!("must be 1 to {MAX_NAME_BYTES} bytes"));
    }
    if name.trim() != name {
        return Some("must not start or end with a space".into());
    }
    if let Some(c) = name
        .chars()
        .find(|&c| c == '/' || c.is_control() || invisible(c))
    {
        return Some(format!(
            "must not hold {} (a slash, control or invisible character)",
            c.escape_unicode()
        ));
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_of_any_script_pass_and_hidden_or_path_characters_do_not() {
        for ok in ["KUC", "HT101", "CAMIÓN1", "CAT 793F #12", "矿卡-7"] {
            assert_eq!(name_problem(ok), None, "{ok}");
        }
        for bad in [
            "",
            " HT1",
            "HT1 ",
            "a/b",
            "HT\u{202E}1",
            "HT\u{200B}1",
            "HT\u{1b}1",
            "HT\n1",
        ] {
            assert!(name_problem(bad).is_some(), "{bad:?}");
        }
        assert!(name_problem(&"x".repeat(MAX_NAME_BYTES)).is_none());
        assert!(name_problem(&"x".repeat(MAX_NAME_BYTES + 1)).is_some());
    }
}
