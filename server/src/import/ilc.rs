//! Microsoft Indoor Location Competition 2.0 path files. (Placeholder: the importer lands
//! from its own branch.)

/// Imports an ILC path file.
pub fn import(_text: &str) -> anyhow::Result<Vec<tofu_core::Event>> {
    anyhow::bail!("ILC importer not built yet")
}

/// The site of an ILC floor.
pub fn site_for(_path: &std::path::Path) -> anyhow::Result<tofu_core::Site> {
    anyhow::bail!("ILC importer not built yet")
}
