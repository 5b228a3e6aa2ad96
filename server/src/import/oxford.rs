//! Oxford step-counter validation files. (Placeholder: the importer lands from its own branch.)

/// Imports an Oxford validation file.
pub fn import(_text: &str) -> anyhow::Result<Vec<tofu_core::Event>> {
    anyhow::bail!("Oxford importer not built yet")
}
