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

/// `message` with each number written out in more than 24 digits put in exponent form: `{}` of an f64
/// writes every digit (1e300 as 301 of them, 1e-300 as 300 zeros), and an error quoting what it got
/// stays one readable line (`got 1e300`).
pub fn short_numbers(message: &str) -> String {
    const LONGEST: usize = 24;
    let bytes = message.as_bytes();
    let mut out = String::with_capacity(message.len());
    let mut i = 0;
    while i < bytes.len() {
        let digit = |k: usize| bytes.get(k).is_some_and(u8::is_ascii_digit);
        if !digit(i) || (i > 0 && (bytes[i - 1].is_ascii_alphanumeric() || bytes[i - 1] == b'.')) {
            // Not the start of a number (a digit inside a word or after a point is part of what is there).
            let c = message[i..].chars().next().expect("in bounds");
            out.push(c);
            i += c.len_utf8();
            continue;
        }
        let start = i;
        while digit(i) {
            i += 1;
        }
        if bytes.get(i) == Some(&b'.') && digit(i + 1) {
            i += 1;
            while digit(i) {
                i += 1;
            }
        }
        let number = &message[start..i];
        match number.parse::<f64>() {
            Ok(v) if number.len() > LONGEST => out.push_str(&format!("{v:e}")),
            _ => out.push_str(number),
        }
    }
    out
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

    /// A range error quoting 1e300 or 1e-300 is one short line; ordinary numbers, numbers inside words
    /// and versions stay as they are.
    #[test]
    fn long_numbers_are_written_short() {
        let huge = format!("got {}, limit {} and {}", 1e300, -1e-300, 5e-324);
        assert_eq!(short_numbers(&huge), "got 1e300, limit -1e-300 and 5e-324");
        let plain = "must be 1 to 100000 (v2.5, HT101, 0.25 m, 123456789012345678901234)";
        assert_eq!(short_numbers(plain), plain);
        assert_eq!(
            short_numbers("ünïcode 1234567890123456789012345"),
            "ünïcode 1.2345678901234568e24"
        );
    }
}
