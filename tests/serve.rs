//! `scolio serve` (feature `web`): a checked plan's folder served with Rerun's web viewer, read
//! over HTTP as a browser reads it, and opened in headless Chromium (Debian's `chromium`, which
//! scripts/test installs): the screenshot shows the report and the viewer's 3D view.
#![cfg(feature = "web")]

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::process::Command;

mod common;
use common::scolio_in as scolio;

/// A two-session plan of the shipped patient, checked with its recordings.
fn checked_plan(name: &str) -> PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let dir = std::env::temp_dir().join(format!("scolio-serve-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = |f: &str| root.join(f).to_string_lossy().into_owned();
    let o = scolio(
        &[
            "plan",
            "new",
            "--scan",
            &p("scans/synthetic_right_thoracic_35deg.ply"),
            "--landmarks",
            &p("scans/synthetic_right_thoracic_35deg.landmarks.json"),
            "--machine",
            &p("assets/exoskeleton/machine.toml"),
            "--target-cobb",
            "28",
            "--sessions",
            "2",
            "--hold",
            "1",
            "--out",
            "plan.toml",
        ],
        &dir,
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = scolio(
        &["plan", "check", "plan.toml", "--out-dir", "out", "--rrd"],
        &dir,
    );
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    dir.join("out")
}

/// GET `path` from `url` (http://HOST:PORT/): status, headers, body.
fn get(url: &str, path: &str) -> (u16, String, Vec<u8>) {
    let host = url.trim_start_matches("http://").trim_end_matches('/');
    let mut s = std::net::TcpStream::connect(host).unwrap();
    write!(
        s,
        "GET {path} HTTP/1.0\r\nHost: {host}\r\nConnection: close\r\n\r\n"
    )
    .unwrap();
    let mut raw = Vec::new();
    s.read_to_end(&mut raw).unwrap();
    let split = raw
        .windows(4)
        .position(|w| w == b"\r\n\r\n")
        .expect("a header");
    let head = String::from_utf8_lossy(&raw[..split]).into_owned();
    let status = head.split_whitespace().nth(1).unwrap().parse().unwrap();
    let mut body = raw[split + 4..].to_vec();
    if head
        .to_ascii_lowercase()
        .contains("transfer-encoding: chunked")
    {
        body = unchunk(&body);
    }
    (status, head, body)
}

fn unchunk(mut b: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    loop {
        let line = b.windows(2).position(|w| w == b"\r\n").unwrap();
        let n = usize::from_str_radix(std::str::from_utf8(&b[..line]).unwrap().trim(), 16).unwrap();
        if n == 0 {
            return out;
        }
        out.extend_from_slice(&b[line + 2..line + 2 + n]);
        b = &b[line + 2 + n + 2..];
    }
}

#[test]
fn the_served_folder_has_the_report_the_recordings_and_the_viewer_and_nothing_else() {
    let out = checked_plan("http");
    let server = scolio_studio::serve::serve(&out, "127.0.0.1:0").unwrap();
    let (status, _, page) = get(&server.url, "/");
    let page = String::from_utf8(page).unwrap();
    assert_eq!(status, 200);
    // The report beside the viewer on the last session (the full correction), both listed.
    assert!(page.contains("src=\"/files/report.html\""), "{page}");
    assert!(
        page.contains("/viewer/?url=http://127.0.0.1:") && page.contains("/files/session_02.rrd"),
        "{page}"
    );
    assert!(page.contains("session_01") && page.contains("session_02"));
    let (_, _, page) = get(&server.url, "/?session=session_01.rrd");
    assert!(
        String::from_utf8(page)
            .unwrap()
            .contains("/files/session_01.rrd&amp;")
    );
    // The folder's files, as written.
    let (status, head, body) = get(&server.url, "/files/report.html");
    assert_eq!(status, 200);
    assert!(head.contains("text/html"), "{head}");
    assert_eq!(body, std::fs::read(out.join("report.html")).unwrap());
    let (status, _, body) = get(&server.url, "/files/session_01.rrd");
    assert_eq!(status, 200);
    assert_eq!(
        body.len(),
        std::fs::metadata(out.join("session_01.rrd")).unwrap().len() as usize
    );
    // The viewer, from inside the program.
    let (status, head, wasm) = get(&server.url, "/viewer/re_viewer_bg.wasm");
    assert_eq!(status, 200);
    assert!(head.contains("application/wasm"), "{head}");
    assert!(
        wasm.len() > 10_000_000 && wasm.starts_with(b"\0asm"),
        "{} bytes",
        wasm.len()
    );
    let (status, _, js) = get(&server.url, "/viewer/");
    assert_eq!(status, 200);
    assert!(String::from_utf8_lossy(&js).contains("re_viewer.js"));
    // Nothing outside the folder, however asked.
    for path in [
        "/files/../plan.toml",
        "/files/%2e%2e/plan.toml",
        "/files//etc/passwd",
        "/files/",
        "/files/missing.rrd",
        "/elsewhere",
    ] {
        let (status, _, _) = get(&server.url, path);
        assert_eq!(status, 404, "{path}");
    }
    // A folder without a report is refused with its name.
    let err = scolio_studio::serve::serve(&out.join(".."), "127.0.0.1:0")
        .err()
        .unwrap();
    assert!(err.contains("report.html"), "{err}");
    drop(server);
    std::fs::remove_dir_all(out.parent().unwrap()).ok();
}

/// The page a colleague opens, in headless Chromium (software WebGL: SwiftShader). The viewer's
/// 41 MB of wasm load and compile in real time, which a screenshot does not wait for: the test
/// opens the page inside a wrapper whose load event a deliberately slow image holds back for
/// `WAIT_S`, then checks the screenshot: the report's text on white on the left, the scan's skin
/// colour in the viewer's 3D view on the right (the welcome screen has none).
#[test]
fn a_browser_shows_the_report_and_the_3d_view_of_the_session() {
    const WAIT_S: u64 = 45;
    let chromium = ["chromium", "chromium-browser"]
        .into_iter()
        .find(|c| Command::new(c).arg("--version").output().is_ok())
        .expect("Debian's chromium package (scripts/test installs it)");
    let out = checked_plan("browser");
    let server = scolio_studio::serve::serve(&out, "127.0.0.1:0").unwrap();
    let wrapper = tiny_http::Server::http("127.0.0.1:0").unwrap();
    let wrapper_url = format!("http://{}/", wrapper.server_addr().to_ip().unwrap());
    let page = format!(
        "<html><body style=\"margin:0\"><iframe src=\"{}\" style=\"border:0;width:1600px;height:1000px;position:absolute;top:0;left:0\"></iframe><img src=\"/slow\" style=\"position:absolute;width:1px;height:1px\"></body></html>",
        server.url
    );
    let wrapper_thread = std::thread::spawn(move || {
        for _ in 0..2 {
            let Ok(r) = wrapper.recv() else { return };
            if r.url() == "/slow" {
                std::thread::sleep(std::time::Duration::from_secs(WAIT_S));
                let _ = r.respond(tiny_http::Response::empty(204));
            } else {
                let html = "Content-Type: text/html"
                    .parse::<tiny_http::Header>()
                    .unwrap();
                let _ = r.respond(tiny_http::Response::from_string(page.clone()).with_header(html));
            }
        }
    });
    let shot = out.join("browser.png");
    let profile = out.join("chromium-profile");
    let o = Command::new(chromium)
        .args([
            "--headless=new",
            "--no-sandbox",
            "--use-angle=swiftshader",
            "--enable-unsafe-swiftshader",
            "--window-size=1600,1000",
            "--hide-scrollbars",
        ])
        .arg(format!("--user-data-dir={}", profile.display()))
        .arg(format!("--screenshot={}", shot.display()))
        .arg(&wrapper_url)
        .output()
        .unwrap();
    wrapper_thread.join().unwrap();
    assert!(
        shot.exists(),
        "no screenshot: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&shot).unwrap()));
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    let (w, h, ch) = (
        info.width as usize,
        info.height as usize,
        info.color_type.samples(),
    );
    let px = |x: usize, y: usize| {
        let i = ch * (y * w + x);
        (buf[i] as i32, buf[i + 1] as i32, buf[i + 2] as i32)
    };
    let share = |x0: f64, x1: f64, y0: f64, y1: f64, f: &dyn Fn((i32, i32, i32)) -> bool| {
        let (mut n, mut hit) = (0, 0);
        for y in (y0 * h as f64) as usize..(y1 * h as f64) as usize {
            for x in (x0 * w as f64) as usize..(x1 * w as f64) as usize {
                n += 1;
                hit += usize::from(f(px(x, y)));
            }
        }
        hit as f64 / n as f64
    };
    // The report: white paper with dark text.
    let white = share(0.02, 0.42, 0.05, 0.6, &|(r, g, b)| {
        r > 240 && g > 240 && b > 240
    });
    let ink = share(0.02, 0.42, 0.05, 0.6, &|(r, g, b)| {
        r < 90 && g < 90 && b < 90
    });
    // The viewer's 3D view: the torso scan in skin colour (reddish, light).
    let skin = share(0.58, 0.81, 0.1, 0.45, &|(r, _, b)| r > 150 && r > b + 25);
    eprintln!("report: white {white:.3}, ink {ink:.3}; 3D view: skin {skin:.3}");
    std::fs::copy(&shot, std::env::temp_dir().join("scolio-serve-browser.png")).ok();
    assert!(
        white > 0.5 && ink > 0.01,
        "the report is not shown: white {white}, ink {ink}"
    );
    assert!(skin > 0.05, "the viewer's 3D view shows no torso: {skin}");
    drop(server);
    std::fs::remove_dir_all(out.parent().unwrap()).ok();
}
