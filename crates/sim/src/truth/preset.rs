//! Presets: named overlays of a virtual-cell file, laid over it key by key.

use super::{File, TruthError};
use std::path::Path;

/// The file with the chosen preset laid over it: (the merged file, the preset's name, every
/// preset's name). A preset is a table of the keys it changes (`[presets.NAME.tracker]` …),
/// merged key by key into the file.
pub(super) fn with_preset(
    f: File,
    text: &str,
    origin: &Path,
    preset: Option<&str>,
) -> Result<(File, String, Vec<String>), TruthError> {
    let names: Vec<String> = f.presets.keys().cloned().collect();
    let invalid =
        |key: &str, message: String| TruthError::Invalid { path: origin.to_owned(), key: key.into(), message };
    if let Some(d) = &f.default_preset
        && !f.presets.contains_key(d)
    {
        return Err(invalid("default_preset", format!("`{d}`: not among the presets ({})", list(&names))));
    }
    let Some(name) = preset.map(str::to_owned).or_else(|| f.default_preset.clone()) else {
        return Ok((f, "none".into(), names));
    };
    let Some(overlay) = f.presets.get(&name) else {
        let have = if names.is_empty() { "the file has none".to_owned() } else { list(&names) };
        return Err(invalid("preset", format!("`{name}`: no such preset ({have})")));
    };
    if overlay.is_empty() {
        return Ok((f, name, names));
    }
    let mut base: toml::Table =
        toml::from_str(text).map_err(|e| TruthError::Parse { path: origin.to_owned(), message: e.to_string() })?;
    merge(&mut base, overlay);
    let merged: File = base
        .try_into()
        .map_err(|e| TruthError::Parse { path: origin.to_owned(), message: format!("preset `{name}`: {e}") })?;
    Ok((merged, name, names))
}

fn list(names: &[String]) -> String {
    names.join(", ")
}

/// Lays `overlay` over `base`, table into table, other values replaced.
fn merge(base: &mut toml::Table, overlay: &toml::Table) {
    for (k, v) in overlay {
        match (base.get_mut(k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            _ => {
                base.insert(k.clone(), v.clone());
            }
        }
    }
}

/// `e` with the preset in effect named, for a value a preset may have set.
pub(super) fn named(e: TruthError, preset: Option<&str>) -> TruthError {
    match (e, preset) {
        (TruthError::Invalid { path, key, message }, Some(p)) if key != "preset" && key != "default_preset" => {
            TruthError::Invalid { path, key, message: format!("{message} (with preset `{p}`)") }
        }
        (e, _) => e,
    }
}
