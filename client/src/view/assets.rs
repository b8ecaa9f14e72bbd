//! The page's files, inside the binary: nothing is fetched from elsewhere (no CDN). The plots
//! are drawn on plain canvases by `assets/view.js` (the project's own code, under its licence).

/// The content type and body of a path, if it is one of the page's.
pub fn get(path: &str) -> Option<(&'static str, &'static [u8])> {
    Some(match path {
        "/" | "/index.html" => (
            "text/html; charset=utf-8",
            include_bytes!("assets/index.html"),
        ),
        "/view.js" => (
            "text/javascript; charset=utf-8",
            include_bytes!("assets/view.js"),
        ),
        "/view.css" => ("text/css; charset=utf-8", include_bytes!("assets/view.css")),
        _ => return None,
    })
}
