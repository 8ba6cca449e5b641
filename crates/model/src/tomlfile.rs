//! Help for errors in the TOML files: the line a key is on, and the nearest valid key for an
//! unknown one.

/// The 1-based line of `key = …` in the `occurrence`-th (1-based) `[table]` or `[[table]]` of
/// `text` (`table` empty: the top level, before any table).
pub fn line_of_key(text: &str, table: &str, occurrence: usize, key: &str) -> Option<usize> {
    let mut seen = 0usize;
    let mut inside = table.is_empty();
    for (i, raw) in text.lines().enumerate() {
        let line = raw.trim();
        if line.starts_with('[') {
            let name = line.trim_start_matches('[').split(']').next().unwrap_or("").trim();
            if table.is_empty() {
                inside = false;
            } else if name == table {
                seen += 1;
                inside = seen == occurrence;
            } else {
                inside = false;
            }
            continue;
        }
        if inside
            && let Some((k, _)) = line.split_once('=')
            && k.trim() == key
        {
            return Some(i + 1);
        }
    }
    None
}

/// Levenshtein distance.
fn distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut prev: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut cur = vec![i + 1; b.len() + 1];
        for (j, cb) in b.iter().enumerate() {
            cur[j + 1] = (prev[j] + usize::from(ca != *cb)).min(prev[j + 1] + 1).min(cur[j] + 1);
        }
        prev = cur;
    }
    prev[b.len()]
}

/// For a parser message "unknown field `x`, expected one of `a`, `b`, …": the nearest valid key,
/// as " (did you mean `a`?)".
pub fn suggestion(message: &str) -> Option<String> {
    let rest = message.split("unknown field `").nth(1)?;
    let (unknown, rest) = rest.split_once('`')?;
    let candidates: Vec<&str> = rest.split('`').skip(1).step_by(2).collect();
    let best = candidates.iter().min_by_key(|c| distance(unknown, c))?;
    (distance(unknown, best) <= unknown.len().max(3) / 2 + 1).then(|| format!("(did you mean `{best}`?)"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_and_suggestions() {
        let t =
            "name = \"x\"\n[[joint]]\na_mm = 1\n[[joint]]\n# c\na_mm = 2\nd_mm = 3\n[tracker]\nposition_sigma_mm = 1\n";
        assert_eq!(line_of_key(t, "joint", 2, "a_mm"), Some(6));
        assert_eq!(line_of_key(t, "joint", 2, "d_mm"), Some(7));
        assert_eq!(line_of_key(t, "tracker", 1, "position_sigma_mm"), Some(9));
        assert_eq!(line_of_key(t, "", 1, "name"), Some(1));
        assert_eq!(line_of_key(t, "joint", 3, "a_mm"), None);
        let m = "unknown field `a_m`, expected one of `alpha_deg`, `a_mm`, `d_mm`";
        assert_eq!(suggestion(m).as_deref(), Some("(did you mean `a_mm`?)"));
        assert_eq!(suggestion("unknown field `zzzzzzzz`, expected one of `a_mm`"), None);
    }
}
