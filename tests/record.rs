//! Headless recordings read back with Rerun's own decoder: entity paths of docs/recording.md, row
//! counts, the time range, values against the simulation, the blueprint and the rendered frames.
#![cfg(feature = "record")]

use rerun::external::re_log_encoding::DecoderApp;
use rerun::log::{Chunk, LogMsg};
use scolio_studio::record::rerun;
use scolio_studio::record::{RecordOptions, TIMELINE, record};
use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;

mod common;

/// Every chunk of the recording store, by entity path; and whether a blueprint came along.
struct Decoded {
    chunks: BTreeMap<String, Vec<Chunk>>,
    blueprint_chunks: usize,
    app_ids: Vec<String>,
}

fn decode(path: &Path) -> Decoded {
    let file = std::fs::File::open(path).unwrap();
    let mut d = Decoded {
        chunks: BTreeMap::new(),
        blueprint_chunks: 0,
        app_ids: Vec::new(),
    };
    for msg in DecoderApp::decode_lazy(std::io::BufReader::new(file)) {
        match msg.unwrap() {
            LogMsg::SetStoreInfo(info) => {
                d.app_ids
                    .push(info.info.store_id.application_id().to_string());
            }
            LogMsg::ArrowMsg(store, arrow) => {
                let chunk = Chunk::from_arrow_msg(&arrow).unwrap();
                if store.kind() == rerun::StoreKind::Blueprint {
                    d.blueprint_chunks += 1;
                } else {
                    d.chunks
                        .entry(chunk.entity_path().to_string())
                        .or_default()
                        .push(chunk);
                }
            }
            LogMsg::BlueprintActivationCommand(_) => {}
        }
    }
    d
}

/// A plot series `GROUP/SERIES` (`/plots/sgp2/e/x`, `.../tau/3`, `.../pads/6`) is instance
/// SERIES of entity GROUP (docs/recording.md); any other path is its own entity, instance 0.
fn series_of<'a>(chunks: &BTreeMap<String, Vec<Chunk>>, path: &'a str) -> (&'a str, usize) {
    if chunks.contains_key(path) {
        return (path, 0);
    }
    let Some((entity, leaf)) = path.rsplit_once('/') else {
        return (path, 0);
    };
    let names = [
        ["x", "y", "z", "alpha", "beta", "gamma"],
        ["vx", "vy", "vz", "wx", "wy", "wz"],
        ["1", "2", "3", "4", "5", "6"],
    ];
    let i = names
        .iter()
        .find_map(|n| n.iter().position(|a| *a == leaf))
        .unwrap_or_else(|| panic!("{path}: no such entity or series"));
    (entity, i)
}

impl Decoded {
    /// Rows on the timeline (static rows apart).
    fn rows(&self, path: &str) -> usize {
        let (path, _) = series_of(&self.chunks, path);
        self.chunks.get(path).map_or(0, |c| {
            c.iter()
                .filter(|c| !c.is_static())
                .map(|c| c.num_rows())
                .sum()
        })
    }

    fn static_rows(&self, path: &str) -> usize {
        self.chunks.get(path).map_or(0, |c| {
            c.iter()
                .filter(|c| c.is_static())
                .map(|c| c.num_rows())
                .sum()
        })
    }

    /// (time in s, value) of a scalar series.
    fn scalars(&self, path: &str) -> Vec<(f64, f64)> {
        let (path, i) = series_of(&self.chunks, path);
        let id = rerun::Scalars::descriptor_scalars().component;
        let mut out = Vec::new();
        for chunk in self
            .chunks
            .get(path)
            .unwrap_or_else(|| panic!("no {path}"))
            .iter()
            .filter(|c| !c.is_static())
        {
            let times = chunk.timelines()[&TIMELINE.into()].times_raw().to_vec();
            let values: Vec<f64> = chunk
                .iter_component::<rerun::components::Scalar>(id)
                .map(|row| row[i].0.0)
                .collect();
            assert_eq!(times.len(), values.len(), "{path}");
            out.extend(times.iter().map(|t| *t as f64 * 1e-9).zip(values));
        }
        out.sort_by(|a, b| a.0.total_cmp(&b.0));
        out
    }

    /// Times (s) at which an entity has rows.
    fn times(&self, path: &str) -> Vec<f64> {
        let mut t: Vec<f64> = self
            .chunks
            .get(path)
            .into_iter()
            .flatten()
            .filter_map(|c| c.timelines().get(&TIMELINE.into()))
            .flat_map(|tc| {
                tc.times_raw()
                    .iter()
                    .map(|t| *t as f64 * 1e-9)
                    .collect::<Vec<_>>()
            })
            .collect();
        t.sort_by(f64::total_cmp);
        t
    }

    fn texts(&self, path: &str) -> Vec<(f64, String)> {
        let id = rerun::TextLog::descriptor_text().component;
        let mut out = Vec::new();
        for chunk in self.chunks.get(path).into_iter().flatten() {
            let times = chunk.timelines()[&TIMELINE.into()].times_raw().to_vec();
            let texts: Vec<String> = chunk
                .iter_component::<rerun::components::Text>(id)
                .map(|row| row[0].as_str().to_string())
                .collect();
            out.extend(times.iter().map(|t| *t as f64 * 1e-9).zip(texts));
        }
        out
    }

    fn images(&self, path: &str) -> Vec<Vec<u8>> {
        let id = rerun::EncodedImage::descriptor_blob().component;
        self.chunks
            .get(path)
            .into_iter()
            .flatten()
            .flat_map(|chunk| {
                chunk
                    .iter_component::<rerun::components::Blob>(id)
                    .map(|row| row[0].0.to_vec())
                    .collect::<Vec<_>>()
            })
            .collect()
    }
}

/// A UDP port free on loopback now.
fn free_port() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// The tests' pairing key as a key file in `name`'s folder (made once).
fn key_file(name: &str) -> String {
    let dir = tmp(name).join("key");
    let path = dir.join("rig.key");
    if !path.exists() {
        common::test_key_file(&dir);
    }
    path.display().to_string()
}

/// Whether the recording ends with Rerun's stream footer (the manifest a reader's store access
/// uses; without it Rerun reads the file as a legacy stream).
fn has_footer(path: &Path) -> bool {
    use rerun::external::re_log_encoding::{Decodable, StreamFooter};
    let bytes = std::fs::read(path).unwrap();
    let n = StreamFooter::ENCODED_SIZE_BYTES;
    bytes.len() >= n && StreamFooter::from_rrd_bytes(&bytes[bytes.len() - n..]).is_ok()
}

fn tmp(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("scolio-record-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn a_recording_holds_the_scene_plots_events_blueprint_and_frames_of_the_run() {
    let (scene, outcome) = common::recorded_scene();
    let dir = tmp("full");
    let path = dir.join("b.rrd");
    let options = RecordOptions {
        frames: 5,
        width: 320,
        height: 240,
        ..RecordOptions::default()
    };
    let report = record(&path, &scene, &outcome, &options).unwrap();
    eprintln!("{report:?}");
    assert_eq!(report.frames_rendered, 5, "{:?}", report.no_images);
    let d = decode(&path);
    let samples = &outcome.result.samples;
    let n = samples.len();
    assert!(d.app_ids.iter().all(|a| a == "scolio-studio"));
    assert!(
        d.blueprint_chunks > 0,
        "the default blueprint travels with the file"
    );

    // The scheme of docs/recording.md.
    for p in [
        "/patient/scan",
        "/exo/ring/hip/mesh",
        "/exo/ring/T4/mesh",
        "/exo/ghost/T7/mesh",
    ] {
        assert_eq!(d.static_rows(p), 1, "{p}: static, logged once");
        assert_eq!(d.rows(p), 0, "{p}: static, logged once");
    }
    for p in [
        "/exo/ring/hip",
        "/exo/ring/T11",
        "/exo/ring/T7",
        "/exo/ring/T4",
        "/exo/ghost/T7",
        "/exo/sgp1/limb/1",
        "/exo/sgp2/limb/3",
        "/exo/sgp3/limb/6",
        "/exo/pads/T11",
        "/exo/pads/T4",
        "/exo/wrench/T7/force",
        "/exo/wrench/T7/moment",
        "/patient/spine",
        "/plots/sgp2/e/x",
        "/plots/sgp2/em/gamma",
        "/plots/sgp2/e_minus_em/y",
        "/plots/sgp2/fe/z",
        "/plots/sgp2/tau/6",
        "/plots/sgp2/ahat/x",
        "/plots/sgp2/bhat/z",
        "/plots/sgp2/am/x",
        "/plots/sgp2/kal_kd/x",
        "/plots/sgp2/desired/kd/x",
    ] {
        assert_eq!(d.rows(p), n, "{p}: one row per control tick");
    }
    // Every CSV column is a plot: the channel table is the recording's as well as the CSV's.
    for c in scolio_studio::sim::channels::channels() {
        let p = format!("/plots/sgp2/{}", c.path);
        assert_eq!(d.rows(&p), n, "{} (CSV {}) is not recorded", p, c.column);
    }
    // The time range is the run's.
    let t = d.times("/exo/sgp2/limb/3");
    assert!((t[0] - samples[0].t).abs() < 1e-9);
    assert!((t[n - 1] - samples[n - 1].t).abs() < 1e-9);
    // Values: the plots are the simulation's (mm and deg for poses, N for forces).
    let ex = d.scalars("/plots/sgp2/e/x");
    let beta = d.scalars("/plots/sgp2/e_minus_em/beta");
    let fz = d.scalars("/plots/sgp2/fe/z");
    let tau3 = d.scalars("/plots/sgp2/tau/3");
    for (k, s) in samples.iter().enumerate() {
        assert!((ex[k].0 - s.t).abs() < 1e-9);
        assert!((ex[k].1 - s.e[0] * 1e3).abs() < 1e-9, "e x at {}", s.t);
        assert!((beta[k].1 - (s.e[4] - s.em[4]).to_degrees()).abs() < 1e-9);
        assert!((fz[k].1 - s.fe[2]).abs() < 1e-9);
        assert!((tau3[k].1 - s.tau[2]).abs() < 1e-9);
    }
    let kd = d.scalars("/plots/sgp2/desired/kd/x");
    assert!(kd.iter().all(|(_, v)| *v == outcome.desired.kd[0]));
    // The logged contact time is the simulation's.
    let contact = samples
        .iter()
        .find(|s| s.contact)
        .expect("run B reaches the plane")
        .t;
    let events = d.texts("/events");
    let logged = events
        .iter()
        .find(|(_, text)| text.starts_with("contact at"))
        .expect("a contact event");
    assert!(
        (logged.0 - contact).abs() < 1e-9,
        "{} vs {contact}",
        logged.0
    );
    eprintln!("contact at {contact} s, events {events:?}");

    // Frames: five PNGs at 320x240, at the scene's sample times, with the patient in view.
    let images = d.images("/render/camera");
    assert_eq!(images.len(), 5);
    assert_eq!(d.times("/render/camera").len(), 5);
    for png in &images {
        let decoder = png::Decoder::new(std::io::Cursor::new(png.as_slice()));
        let mut reader = decoder.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height), (320, 240));
        let bg = buf
            .chunks(4)
            .filter(|p| p[0] < 40 && p[1] < 40 && p[2] < 50)
            .count() as f64
            / (320.0 * 240.0);
        let share = |f: &dyn Fn(i32, i32) -> bool| {
            buf.chunks(4)
                .filter(|p| f(p[0] as i32, p[2] as i32))
                .count() as f64
                / (320.0 * 240.0)
        };
        let skin = share(&|r, b| r > b + 20);
        let ring = share(&|r, b| b > r + 20);
        eprintln!("frame: background {bg:.3}, skin {skin:.3}, ring {ring:.3}");
        // The oblique default view: the torso fills about a fifth, the rings a few per cent.
        assert!(skin > 0.08 && skin < 0.5, "skin share {skin}");
        assert!(ring > 0.01 && ring < 0.3, "ring share {ring}");
        assert!(bg > 0.3, "background share {bg}");
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// `scolio record ARGS --rrd RRD` with extra environment: (success, stderr).
fn record_cli(args: &str, rrd: &Path, env: &[(&str, &Path)]) -> (bool, String) {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_scolio"));
    cmd.arg("record")
        .args(args.split_whitespace())
        .arg("--rrd")
        .arg(rrd);
    for (k, v) in env {
        cmd.env(k, v);
    }
    let out = cmd.output().unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn without_an_adapter_the_recording_keeps_all_data_and_says_there_are_no_frames() {
    let dir = tmp("noadapter");
    let path = dir.join("c.rrd");
    // No Metal adapter on Linux.
    let args = "--run C --controller ic --frames 3 --contact-limit report";
    let (ok, err) = record_cli(args, &path, &[("WGPU_BACKEND", Path::new("metal"))]);
    assert!(ok, "{err}");
    assert!(
        err.contains("no rendered frames") && err.contains("no graphics adapter"),
        "{err}"
    );
    let d = decode(&path);
    assert!(d.rows("/plots/sgp2/e/x") > 1000);
    assert_eq!(d.images("/render/camera").len(), 0);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bad_record_requests_fail_with_a_clear_message_and_write_nothing() {
    let dir = tmp("bad");
    let path = dir.join("x.rrd");
    let (ok, err) = record_cli("--run B --controller mraic --dt=-1", &path, &[]);
    assert!(!ok && err.contains("dt = -1"), "{err}");
    assert!(!path.exists());
    // A bad image size loses the frames, not the data.
    let (ok, err) = record_cli("--run B --controller mraic --width 0", &path, &[]);
    assert!(ok, "data is still written: {err}");
    assert!(err.contains("0x480"), "{err}");
    let args = "--run B --controller mraic --scan /nonexistent.ply --landmarks /nonexistent.json";
    let (ok, err) = record_cli(args, &dir.join("y.rrd"), &[]);
    assert!(!ok && err.contains("/nonexistent.ply"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn recording_phones_nowhere_and_leaves_no_analytics_state() {
    // Rerun's analytics crate is not built at all: the recorder takes Rerun's logging SDK
    // (re_sdk) without the `rerun` crate, whose `analytics` feature would bring it, and the
    // lock file, which lists every package any feature of this build could use, has no
    // re_analytics ...
    let lock: toml::Table =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("Cargo.lock"))
            .unwrap()
            .parse()
            .unwrap();
    let packages: Vec<&str> = lock["package"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["name"].as_str().unwrap())
        .collect();
    assert!(packages.contains(&"re_sdk"), "the lock file is read");
    assert!(!packages.contains(&"re_analytics"), "{packages:?}");
    // ... and a recording in a fresh home writes no Rerun configuration or analytics data there
    // (Rerun's analytics keep their id and queue under the config and data directories).
    let home = tmp("home");
    let (config, data, cache) = (home.join("config"), home.join("data"), home.join("cache"));
    let env = [
        ("HOME", home.as_path()),
        ("XDG_CONFIG_HOME", &config),
        ("XDG_DATA_HOME", &data),
        ("XDG_CACHE_HOME", &cache),
    ];
    let (ok, err) = record_cli(
        "--run B --controller ic --frames 0",
        &home.join("b.rrd"),
        &env,
    );
    assert!(ok, "{err}");
    let left: Vec<_> = walk(&home)
        .into_iter()
        .filter(|p| p.to_string_lossy().to_lowercase().contains("rerun"))
        .collect();
    assert!(left.is_empty(), "{left:?}");
    std::fs::remove_dir_all(&home).ok();
}

fn walk(dir: &Path) -> Vec<std::path::PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let p = e.path();
        if p.is_dir() {
            out.extend(walk(&p));
        }
        out.push(p);
    }
    out
}

#[test]
fn a_live_session_with_the_software_rig_is_recorded_like_a_simulation() {
    let (rig, host) = (free_port(), free_port());
    let emulator = Command::new(env!("CARGO_BIN_EXE_scolio"))
        .args(["rig-emulator", "--duration", "3"])
        .args(["--key", &key_file("live")])
        .args(["--bind", &format!("127.0.0.1:{rig}")])
        .args(["--peer", &format!("127.0.0.1:{host}")])
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let dir = tmp("live");
    let path = dir.join("live.rrd");
    let args = format!(
        "--source udp://127.0.0.1:{host} --rig 127.0.0.1:{rig} --duration 2 --controller mraic --frames 2 --width 160 --height 120 --key {}",
        key_file("live")
    );
    let (ok, err) = record_cli(&args, &path, &[]);
    let out = emulator.wait_with_output().unwrap();
    eprintln!("{err}\n{}", String::from_utf8_lossy(&out.stderr));
    assert!(ok, "{err}");
    // Both ends' link counters: the host's, and the rig's last report (version 2): one
    // handshake each, nothing refused.
    assert!(
        err.contains("host link:") && err.contains("1 handshakes"),
        "{err}"
    );
    assert!(err.contains("rig link (its last report)"), "{err}");
    assert!(
        err.contains("refused: 0 bad tag, 0 another key, 0 old session"),
        "{err}"
    );
    let rig_err = String::from_utf8_lossy(&out.stderr);
    assert!(
        rig_err.contains("rig link:") && rig_err.contains("1 handshakes"),
        "{rig_err}"
    );
    // A session that ended cleanly has Rerun's footer (issue 29: the reader warned of a legacy
    // format); its messages read back as before. The mechanism is `record::live::add_footer`:
    // without it the file has none (checked once).
    assert!(has_footer(&path), "the recording has Rerun's footer");
    let d = decode(&path);
    // The recording's plots at the default 100 samples per second of rig time, its 3D frames
    // at 25; the session log beside it has every message at 1 kHz. Judged against the messages
    // the host took (its 2 s of wall time hold fewer on a loaded machine: 168 plot samples in a
    // CI run with the other recordings rendering beside it), and the frames still on their way
    // when it ends.
    let (_, csv_rows) = read_partial_csv(&path.with_extension("session").join("telemetry.csv"));
    let messages = csv_rows.len();
    assert!(messages > 1400, "{messages} messages in 2 s at 1 kHz");
    let rows = d.rows("/plots/sgp2/e/x");
    assert!(
        rows.abs_diff(messages / 10) <= 15,
        "{rows} samples for {messages} messages at 100 per 1000"
    );
    let frames = d.rows("/exo/sgp2/limb/1");
    assert!(
        frames + 15 >= messages / 40 && frames <= messages / 40 + 8,
        "{frames} 3D frames for {messages} messages at 25 per 1000"
    );
    assert_eq!(d.rows("/plots/sgp2/kal_kd/x"), rows);
    // Every SGP is plotted, each with its own impedance estimate and its ring's pads.
    for k in [1, 3] {
        assert_eq!(d.rows(&format!("/plots/sgp{k}/kal_kd/x")), rows, "SGP{k}");
        assert_eq!(d.rows(&format!("/plots/sgp{k}/pads/6")), rows, "SGP{k}");
    }
    assert_eq!(d.images("/render/camera").len(), 2);
    std::fs::remove_dir_all(&dir).ok();
}

/// A machine run (run M, all three SGPs at once) records the plots of every SGP under
/// /plots/sgp1, /plots/sgp2, /plots/sgp3, with its ring's pad forces and every sample
/// (tests/scene.rs checks the machine's scene itself).
#[test]
fn a_machine_run_records_every_sgp_and_all_three_rings_move() {
    let dir = tmp("machine");
    let path = dir.join("m.rrd");
    let machine = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/exoskeleton/machine.toml");
    let args = format!(
        "--run M --controller ic --frames 0 --machine {}",
        machine.display()
    );
    let (ok, err) = record_cli(&args, &path, &[]);
    assert!(ok, "{err}");
    let d = decode(&path);
    for k in 1..=3 {
        for entity in ["e/x", "tau/6", "fe/y", "pads/1", "pads/6", "kal_kd/y"] {
            let p = format!("/plots/sgp{k}/{entity}");
            assert_eq!(d.rows(&p), 3001, "{p}");
        }
        // Every SGP's actuators work: its force plot is not zero.
        let tau = d.scalars(&format!("/plots/sgp{k}/tau/1"));
        assert!(
            tau.iter().any(|(_, v)| v.abs() > 0.5),
            "SGP{k} carries load"
        );
    }
    let pads = d.scalars("/plots/sgp2/pads/1");
    assert!(pads.iter().any(|(_, v)| v.abs() > 0.1), "T7's pads press");
    std::fs::remove_dir_all(&dir).ok();
}

/// The rows of a CSV table up to the first incomplete or unreadable one (a file whose writer was
/// killed may end mid-row): the header and every complete row.
fn read_partial_csv(path: &Path) -> (Vec<String>, Vec<Vec<f64>>) {
    let mut r = csv::Reader::from_path(path).unwrap();
    let header: Vec<String> = r.headers().unwrap().iter().map(String::from).collect();
    let mut rows = Vec::new();
    for rec in r.records() {
        let Ok(rec) = rec else { break };
        let Ok(row) = rec
            .iter()
            .map(|x| x.parse::<f64>())
            .collect::<Result<Vec<_>, _>>()
        else {
            break;
        };
        if row.len() != header.len() {
            break;
        }
        rows.push(row);
    }
    (header, rows)
}

/// The latest time of a series in a recording read up to its first undecodable message (a
/// recorder killed mid-write leaves a partial last message).
fn latest_time_readable(path: &Path, entity: &str) -> (f64, usize) {
    let file = std::fs::File::open(path).unwrap();
    let (mut latest, mut messages) = (f64::NEG_INFINITY, 0);
    for msg in DecoderApp::decode_lazy(std::io::BufReader::new(file)) {
        let Ok(msg) = msg else { break };
        messages += 1;
        if let LogMsg::ArrowMsg(store, arrow) = msg {
            let chunk = Chunk::from_arrow_msg(&arrow).unwrap();
            let times = chunk.timelines().get(&TIMELINE.into());
            if store.kind() == rerun::StoreKind::Recording
                && chunk.entity_path().to_string() == entity
                && let Some(tc) = times
            {
                for t in tc.times_raw() {
                    latest = latest.max(*t as f64 * 1e-9);
                }
            }
        }
    }
    (latest, messages)
}

/// `kill -9` of the recorder in the middle of a live session: both files it leaves read up to
/// within a second of the kill (the session log row by row, the recording message by message).
/// The mechanism is the incremental writing (the session log by the session's thread, the
/// recording by `record::LiveRecorder` in 0.5 s batches, each flushed); a recorder that keeps the
/// session in memory and writes it at the end (as `record --source` did before) leaves nothing,
/// and this test fails (checked once). It also runs
/// without --controller: the rig's own is kept (the software rig starts with none).
#[test]
fn a_recorder_killed_mid_session_leaves_both_files_readable_to_the_last_second() {
    let (rig, host) = (free_port(), free_port());
    let mut emulator = Command::new(env!("CARGO_BIN_EXE_scolio"))
        .args(["rig-emulator", "--duration", "30"])
        .args(["--key", &key_file("killed")])
        .args(["--bind", &format!("127.0.0.1:{rig}")])
        .args(["--peer", &format!("127.0.0.1:{host}")])
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let dir = tmp("killed");
    let rrd = dir.join("killed.rrd");
    let csv = dir.join("killed.session").join("telemetry.csv");
    let mut recorder = Command::new(env!("CARGO_BIN_EXE_scolio"))
        .args(["record", "--source", &format!("udp://127.0.0.1:{host}")])
        .args(["--key", &key_file("killed")])
        .args(["--rig", &format!("127.0.0.1:{rig}"), "--duration", "30"])
        .args(["--frames", "0", "--rrd"])
        .arg(&rrd)
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // The first flushed message: the session's data starts no later than this.
    let t0 = std::time::Instant::now();
    let seen = loop {
        let rows = std::fs::read_to_string(&csv).map_or(0, |s| s.lines().count());
        if rows > 1 {
            break std::time::Instant::now();
        }
        assert!(t0.elapsed().as_secs() < 20, "no telemetry written in 20 s");
        std::thread::sleep(std::time::Duration::from_millis(10));
    };
    std::thread::sleep(std::time::Duration::from_millis(2500));
    recorder.kill().unwrap(); // SIGKILL
    let killed = std::time::Instant::now();
    recorder.wait().unwrap();
    emulator.kill().ok();
    emulator.wait().ok();
    let span = killed.duration_since(seen).as_secs_f64();
    let (header, rows) = read_partial_csv(&csv);
    assert_eq!(header.len(), 77, "the session log's columns");
    // host_time_us: the host's clock since the session started (the rig's clock goes on from
    // before the recorder listened).
    let last_t = rows.last().unwrap()[0] * 1e-6;
    assert!(
        last_t >= span - 1.0,
        "the CSV ends at {last_t:.3} s of a session of at least {span:.3} s"
    );
    // Killed, it has no footer and reads as a stream.
    assert!(!has_footer(&rrd), "a killed recording has no footer");
    let (latest, messages) = latest_time_readable(&rrd, "/plots/sgp2/kal_kd");
    assert!(messages > 10, "{messages} messages readable");
    assert!(
        latest >= span - 1.0,
        "the recording ends at {latest:.3} s of a session of at least {span:.3} s"
    );
    std::fs::remove_dir_all(&dir).ok();
}
