//! A real PostgreSQL server for the tests, started once per test process: `initdb` in a
//! private folder, the server on a Unix socket only (no TCP port), run as the `postgres` user
//! when the tests run as root (CI does; PostgreSQL refuses to run as root), and stopped when the
//! test process ends, however it ends (the kernel's parent-death signal, SIGINT: a fast
//! shutdown). Each test gets a database of its own.
//!
//! Without the server's binaries the tests that need them fail, saying what to install; they
//! never pass quietly.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;
use std::time::{Duration, Instant};

/// The superuser `initdb` creates (trust authentication, on the private socket only).
const SUPERUSER: &str = "scolio";

struct Server {
    socket_dir: PathBuf,
}

impl Server {
    fn url(&self, database: &str) -> String {
        let host: String = self
            .socket_dir
            .to_str()
            .expect("a UTF-8 temporary folder")
            .replace('/', "%2F");
        format!("postgresql://{SUPERUSER}@{host}/{database}")
    }
}

static SERVER: OnceLock<Result<Server, String>> = OnceLock::new();

/// A new, empty database on the test server, as the URL `--db` takes.
pub fn database(name: &str) -> String {
    let server = match SERVER.get_or_init(start) {
        Ok(s) => s,
        Err(e) => panic!("{e}"),
    };
    let db = format!("t_{name}").to_lowercase();
    // One at a time: CREATE DATABASE copies template1, which must have no other session.
    static CREATING: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let _one = CREATING.lock().unwrap_or_else(|e| e.into_inner());
    let mut admin = postgres::Client::connect(&server.url("postgres"), postgres::NoTls)
        .unwrap_or_else(|e| panic!("the test server: {e:?}"));
    // Each its own statement: CREATE DATABASE runs outside a transaction.
    for statement in [
        format!("DROP DATABASE IF EXISTS {db}"),
        format!("CREATE DATABASE {db}"),
    ] {
        admin
            .batch_execute(&statement)
            .unwrap_or_else(|e| panic!("{statement}: {e:?}"));
    }
    server.url(&db)
}

/// The folder of `initdb` and `postgres`: `SCOLIO_PG_BIN`, else the newest of Debian's
/// `/usr/lib/postgresql/<major>/bin`, else `pg_config --bindir`.
fn bin_dir() -> Result<PathBuf, String> {
    if let Ok(d) = std::env::var("SCOLIO_PG_BIN") {
        return Ok(d.into());
    }
    let mut majors: Vec<(u32, PathBuf)> = std::fs::read_dir("/usr/lib/postgresql")
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| {
            let major = e.file_name().to_str()?.parse().ok()?;
            let bin = e.path().join("bin");
            bin.join("initdb").exists().then_some((major, bin))
        })
        .collect();
    majors.sort();
    if let Some((_, bin)) = majors.pop() {
        return Ok(bin);
    }
    if let Ok(out) = Command::new("pg_config").arg("--bindir").output() {
        let bin = PathBuf::from(String::from_utf8_lossy(&out.stdout).trim());
        if bin.join("initdb").exists() && bin.join("postgres").exists() {
            return Ok(bin);
        }
    }
    Err(
        "PostgreSQL's server binaries (initdb, postgres) were not found: install them \
         (`apt-get install postgresql`; scripts/test does) or set SCOLIO_PG_BIN to their folder"
            .into(),
    )
}

/// Who the server runs as: this user, or `postgres` when this is root.
fn server_user() -> Result<(u32, u32), String> {
    // SAFETY: geteuid and getpwnam read process and system state; the passwd entry is read
    // before any other call could overwrite it.
    unsafe {
        if libc::geteuid() != 0 {
            return Ok((libc::getuid(), libc::getgid()));
        }
        let pw = libc::getpwnam(c"postgres".as_ptr());
        if pw.is_null() {
            return Err(
                "the tests run as root and PostgreSQL refuses to: they run the server as \
                        the user `postgres`, which does not exist (`apt-get install postgresql` \
                        creates it)"
                    .into(),
            );
        }
        Ok(((*pw).pw_uid, (*pw).pw_gid))
    }
}

/// Remove the folders of earlier test processes that are gone (their servers stopped with them).
fn sweep_stale(tmp: &Path) {
    for e in std::fs::read_dir(tmp).into_iter().flatten().flatten() {
        let name = e.file_name();
        let Some(pid) = name
            .to_str()
            .and_then(|n| n.strip_prefix("scolio-pg-"))
            .and_then(|p| p.parse::<u32>().ok())
        else {
            continue;
        };
        if !Path::new(&format!("/proc/{pid}")).exists() {
            let _ = std::fs::remove_dir_all(e.path());
        }
    }
}

fn start() -> Result<Server, String> {
    use std::os::unix::process::CommandExt;
    let bin = bin_dir()?;
    let (uid, gid) = server_user()?;
    let tmp = std::env::temp_dir();
    sweep_stale(&tmp);
    let base = tmp.join(format!("scolio-pg-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&base);
    let data = base.join("data");
    let socket_dir = base.join("sock");
    std::fs::create_dir_all(&socket_dir).map_err(|e| format!("{}: {e}", base.display()))?;
    for d in [&base, &socket_dir] {
        std::os::unix::fs::chown(d, Some(uid), Some(gid))
            .map_err(|e| format!("{}: {e}", d.display()))?;
    }
    let init = Command::new(bin.join("initdb"))
        .arg("-D")
        .arg(&data)
        .args(["-U", SUPERUSER, "--auth=trust", "-E", "UTF8", "--locale=C"])
        .uid(uid)
        .gid(gid)
        .output()
        .map_err(|e| format!("{}: {e}", bin.join("initdb").display()))?;
    if !init.status.success() {
        return Err(format!(
            "initdb failed: {}",
            String::from_utf8_lossy(&init.stderr)
        ));
    }
    let log = base.join("server.log");
    let log_file = std::fs::File::create(&log).map_err(|e| format!("{}: {e}", log.display()))?;
    let mut server = Command::new(bin.join("postgres"));
    server
        .arg("-D")
        .arg(&data)
        .arg("-k")
        .arg(&socket_dir)
        .args(["-c", "listen_addresses=", "-c", "max_connections=200"])
        .uid(uid)
        .gid(gid)
        .stdout(log_file.try_clone().map_err(|e| e.to_string())?)
        .stderr(log_file);
    // SAFETY: prctl is async-signal-safe; it runs in the child after the change of user (which
    // would clear it), before exec.
    unsafe {
        server.pre_exec(|| {
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGINT) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    // The parent-death signal follows the thread that forked the server, so a thread that
    // lives as long as the process does it (a test's own thread ends with the test).
    let (sent, got) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let spawned = server.spawn();
        let failed = spawned.is_err();
        let _ = sent.send(spawned);
        if !failed {
            loop {
                std::thread::park();
            }
        }
    });
    let mut child = got
        .recv()
        .map_err(|e| e.to_string())?
        .map_err(|e| format!("{}: {e}", bin.join("postgres").display()))?;
    let s = Server { socket_dir };
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        match postgres::Client::connect(&s.url("postgres"), postgres::NoTls) {
            Ok(_) => return Ok(s),
            Err(e) if Instant::now() > deadline => {
                return Err(format!(
                    "the test server did not answer in 60 s ({e}); its log: {}",
                    std::fs::read_to_string(&log).unwrap_or_default()
                ));
            }
            Err(_) => {}
        }
        if let Ok(Some(status)) = child.try_wait() {
            return Err(format!(
                "the test server exited ({status}); its log: {}",
                std::fs::read_to_string(&log).unwrap_or_default()
            ));
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}
