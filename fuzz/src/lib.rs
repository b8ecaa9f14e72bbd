//! cargo fuzz targets of microgrip; the properties are in [`checks`].
pub mod checks;
