//! `scolio serve DIR` (feature `web`): a checked plan's folder in a browser, without installing
//! anything (docs/plans.md "In a browser"). One HTTP server on one address serves:
//!
//! - `/`: the page a colleague opens: the report (report.html) beside Rerun's web viewer playing
//!   a session's recording (`session_NN.rrd`), with the sessions to choose from;
//! - `/files/NAME`: the folder's files (the report, its figures, the recordings, the
//!   trajectories), nothing outside it;
//! - `/viewer/`: Rerun's web viewer, its wasm and JS as the `re_web_viewer_server` crate ships them
//!   inside the program (nothing is downloaded at run time; the viewer reads the recording from
//!   `/files/`, the same origin).
//!
//! tiny_http (the server Rerun's own viewer server is built on) answers on its own threads.

use std::path::{Path, PathBuf};

/// A running server: its address, and the thread answering until it is dropped.
pub struct ReportServer {
    server: std::sync::Arc<tiny_http::Server>,
    thread: Option<std::thread::JoinHandle<()>>,
    pub url: String,
}

impl Drop for ReportServer {
    fn drop(&mut self) {
        self.server.unblock();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl ReportServer {
    /// Answer until the process ends.
    pub fn block(mut self) {
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// The recordings of the folder (`*.rrd`), by name.
pub fn recordings(dir: &Path) -> Vec<String> {
    let mut out: Vec<String> = std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .filter_map(|e| e.ok())
        .filter_map(|e| e.file_name().into_string().ok())
        .filter(|n| n.ends_with(".rrd"))
        .collect();
    out.sort();
    out
}

/// Serve `dir` (a `scolio plan check --rrd` output folder) on `bind` (`127.0.0.1:9090`; port 0
/// for any free one).
pub fn serve(dir: &Path, bind: &str) -> Result<ReportServer, String> {
    if !dir.join("report.html").is_file() {
        return Err(format!(
            "{}: no report.html (a folder written by `scolio plan check --rrd`)",
            dir.display()
        ));
    }
    let dir = dir
        .canonicalize()
        .map_err(|e| format!("{}: {e}", dir.display()))?;
    let viewer = re_web_viewer_server::WebViewerData::load(None)
        .map_err(|e| format!("Rerun's web viewer: {e}"))?;
    let server =
        tiny_http::Server::http(bind).map_err(|e| format!("cannot serve on {bind}: {e}"))?;
    let addr = server
        .server_addr()
        .to_ip()
        .ok_or("the server has no IP address")?;
    let url = format!("http://{addr}/");
    let server = std::sync::Arc::new(server);
    let thread = {
        let server = server.clone();
        std::thread::Builder::new()
            .name("scolio-serve".into())
            .spawn(move || {
                for request in server.incoming_requests() {
                    // A client that went away is its own business.
                    let _ = respond(&dir, &viewer, addr, request);
                }
            })
            .map_err(|e| e.to_string())?
    };
    Ok(ReportServer {
        server,
        thread: Some(thread),
        url,
    })
}

fn header(s: &str) -> tiny_http::Header {
    s.parse().expect("a fixed header")
}

fn mime_of(name: &str) -> &'static str {
    match name.rsplit('.').next().unwrap_or("") {
        "html" => "text/html; charset=utf-8",
        "svg" => "image/svg+xml",
        "png" => "image/png",
        "json" => "application/json",
        "toml" | "csv" | "txt" => "text/plain; charset=utf-8",
        "js" => "text/javascript",
        "wasm" => "application/wasm",
        _ => "application/octet-stream",
    }
}

/// A file of the folder by its URL path under `/files/`: plain names and sub-folders only (no
/// `..`, no absolute path), and it must still lie in the folder once links are followed.
fn file_of(dir: &Path, rest: &str) -> Option<PathBuf> {
    let rest = percent_decoded(rest)?;
    let rel = Path::new(&rest);
    if rest.is_empty()
        || rel.is_absolute()
        || rel
            .components()
            .any(|c| !matches!(c, std::path::Component::Normal(_)))
    {
        return None;
    }
    let path = dir.join(rel).canonicalize().ok()?;
    (path.starts_with(dir) && path.is_file()).then_some(path)
}

/// `%20` and the like in a URL path; `None` for a non-UTF-8 result.
fn percent_decoded(s: &str) -> Option<String> {
    percent_encoding::percent_decode_str(s)
        .decode_utf8()
        .ok()
        .map(|c| c.into_owned())
}

fn respond(
    dir: &Path,
    viewer: &re_web_viewer_server::WebViewerData,
    bound: std::net::SocketAddr,
    request: tiny_http::Request,
) -> std::io::Result<()> {
    let url = request.url().to_string();
    let path = url.split('?').next().unwrap_or(&url);
    let (mime, bytes): (&str, std::borrow::Cow<'_, [u8]>) = match path {
        "/" | "/index.html" => {
            // The viewer takes the recording's full URL: this server as the browser reached it.
            let host = request
                .headers()
                .iter()
                .find(|h| h.field.equiv("Host"))
                .map(|h| h.value.as_str().to_string())
                .unwrap_or_else(|| bound.to_string());
            (
                "text/html; charset=utf-8",
                index_page(dir, &url, &host).into_bytes().into(),
            )
        }
        "/viewer/" | "/viewer/index.html" => ("text/html", viewer.index_html().into()),
        "/viewer/re_viewer.js" => ("text/javascript", viewer.viewer_js().into()),
        "/viewer/re_viewer_bg.wasm" => ("application/wasm", viewer.viewer_wasm().into()),
        "/viewer/sw.js" => ("text/javascript", viewer.sw_js().into()),
        "/viewer/favicon.ico" | "/favicon.ico" => ("image/x-icon", viewer.favicon().into()),
        "/signed-in" => ("text/html", viewer.signed_in_html().into()),
        "/signed-out" => ("text/html", viewer.signed_out_html().into()),
        _ => match path.strip_prefix("/files/").and_then(|r| file_of(dir, r)) {
            Some(file) => match std::fs::read(&file) {
                Ok(b) => (mime_of(&file.to_string_lossy()), b.into()),
                Err(_) => return request.respond(tiny_http::Response::empty(500)),
            },
            None => {
                return request.respond(
                    tiny_http::Response::from_string(format!("{path}: not in this plan's folder"))
                        .with_status_code(404),
                );
            }
        },
    };
    let len = bytes.len();
    let mut response = tiny_http::Response::from_data(bytes.into_owned())
        .with_header(header(&format!("Content-Type: {mime}")));
    // The viewer's loader reads the wasm's size from this header (the body is chunked).
    response.add_header(header(&format!("rerun-final-length: {len}")));
    response.add_header(header("Cache-Control: no-cache"));
    request.respond(response)
}

/// The page: the report beside the viewer on one session's recording (`?session=NAME`, the
/// last by default: the full correction), and the list of sessions.
fn index_page(dir: &Path, url: &str, host: &str) -> String {
    let sessions = recordings(dir);
    let wanted = url
        .split_once('?')
        .and_then(|(_, q)| q.split('&').find_map(|kv| kv.strip_prefix("session=")))
        .and_then(percent_decoded);
    let shown = wanted
        .filter(|w| sessions.contains(w))
        .or_else(|| sessions.last().cloned());
    let esc = |s: &str| {
        s.replace('&', "&amp;")
            .replace('<', "&lt;")
            .replace('>', "&gt;")
            .replace('"', "&quot;")
    };
    let links: String = sessions
        .iter()
        .map(|s| {
            let cls = if Some(s) == shown.as_ref() {
                " class=\"on\""
            } else {
                ""
            };
            format!(
                "<a{cls} href=\"/?session={n}\">{t}</a>",
                n = esc(s),
                t = esc(s.trim_end_matches(".rrd"))
            )
        })
        .collect();
    let viewer = match &shown {
        Some(s) => format!(
            "<iframe id=\"viewer\" title=\"Rerun viewer: {t}\" src=\"/viewer/?url={u}&amp;hide_welcome_screen&amp;renderer=webgl\"></iframe>",
            t = esc(s),
            u = esc(&format!("http://{host}/files/{s}"))
        ),
        None => "<p class=\"none\">No recordings in this folder: check the plan with <code>scolio plan check --rrd</code>.</p>".into(),
    };
    format!(
        r#"<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>scolio-studio plan</title>
<style>
html, body {{ margin: 0; height: 100%; font-family: sans-serif; }}
body {{ display: flex; flex-direction: column; }}
header {{ padding: 6px 10px; background: #1e2a38; color: #eee; font-size: 14px; }}
header a {{ color: #9cc7ff; margin-right: 10px; text-decoration: none; }}
header a.on {{ color: #fff; font-weight: bold; text-decoration: underline; }}
main {{ flex: 1; display: flex; min-height: 0; }}
#report {{ width: 45%; border: 0; border-right: 1px solid #999; background: #fff; }}
#viewer {{ flex: 1; border: 0; }}
.none {{ padding: 20px; }}
</style></head>
<body><header>scolio-studio: the plan's report and each session in Rerun's viewer &middot; {links}</header>
<main><iframe id="report" title="report" src="/files/report.html"></iframe>{viewer}</main>
</body></html>
"#
    )
}
