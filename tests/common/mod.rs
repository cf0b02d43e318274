//! Shared helpers of the integration tests.
#![allow(dead_code)]

use scolio_studio::io::sgp_toml::paper_sgp2;
use scolio_studio::model::pose::{Pose, Twist, Vec3};
use scolio_studio::model::sgp::{CoriolisForm, Sgp, TransverseInertia};
use scolio_studio::model::trajectory::{PAPER_Q0, Segment, SegmentKind, Trajectory};
use scolio_studio::sim::noise::SplitMix64;

/// `sgp` as a controller's model: every kinematic and inertial parameter off by up to 30 % (the
/// paper's perturbation), drawn from `seed`.
pub fn perturbed(sgp: &Sgp, seed: u64) -> Sgp {
    scolio_studio::sim::perturb::perturb_model(
        sgp,
        &scolio_studio::sim::perturb::Perturbation {
            kinematic: 0.3,
            inertial: 0.3,
            seed,
            form: Default::default(),
        },
    )
    .unwrap()
}

/// The `scolio` binary run in `dir` with `args`, as a user runs it.
pub fn scolio_in(args: &[&str], dir: &std::path::Path) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_scolio"))
        .args(args)
        .current_dir(dir)
        .output()
        .unwrap()
}

/// The shipped plan's text with its patient's paths made absolute: written anywhere, it opens
/// the same patient.
pub fn shipped_plan_text() -> String {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    std::fs::read_to_string(root.join("assets/plans/shipped_25deg.toml"))
        .unwrap()
        .replace("../../scans", &root.join("scans").display().to_string())
        .replace(
            "../exoskeleton",
            &root.join("assets/exoskeleton").display().to_string(),
        )
}

/// Deterministic pseudo-random numbers (the engine's seeded generator), so every run tests the
/// same poses.
pub struct Rng(SplitMix64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Self(SplitMix64::new(seed))
    }
    /// Uniform in [lo, hi).
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.0.unit()
    }
    pub fn vec3(&mut self, half: f64) -> Vec3 {
        Vec3::new(
            self.uniform(-half, half),
            self.uniform(-half, half),
            self.uniform(-half, half),
        )
    }
}

pub fn sgp2() -> Sgp {
    paper_sgp2()
}

pub fn sgp2_with(coriolis: CoriolisForm, transverse: TransverseInertia) -> Sgp {
    let mut s = paper_sgp2();
    s.coriolis = coriolis;
    s.transverse_inertia = transverse;
    s
}

/// A pose within the required workspace around q0: +-50 mm, +-20 deg.
pub fn workspace_pose(rng: &mut Rng) -> Pose {
    let deg20 = 20f64.to_radians();
    let mut chi = PAPER_Q0;
    for (k, c) in chi.iter_mut().enumerate() {
        *c += if k < 3 {
            rng.uniform(-0.05, 0.05)
        } else {
            rng.uniform(-deg20, deg20)
        };
    }
    Pose::from_xyz_angles(&chi)
}

pub fn random_twist(rng: &mut Rng) -> Twist {
    Twist::new(rng.vec3(0.3), rng.vec3(3.0))
}

/// The fast rotating sine of the model-core issue, from q0.
pub fn issue_sine() -> Trajectory {
    Trajectory::new(
        PAPER_Q0,
        vec![Segment {
            kind: SegmentKind::Sine {
                amplitude: [0.01, 0.01, 0.005, 0.1, 0.05, 0.1],
                frequency: 1.5,
            },
            duration: 1.0,
        }],
    )
    .unwrap()
}

/// The shipped default patient: its scan and its spine.
pub fn shipped_patient() -> (
    scolio_studio::patient::mesh::TriMesh,
    scolio_studio::patient::spine::Spine,
) {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scans");
    let scan = scolio_studio::io::mesh_io::load_mesh(
        &dir.join("synthetic_right_thoracic_35deg.ply"),
        None,
    )
    .unwrap()
    .mesh;
    let lm = scolio_studio::io::landmarks::load_landmarks(
        &dir.join("synthetic_right_thoracic_35deg.landmarks.json"),
    )
    .unwrap();
    (scan, lm.spine)
}

/// Run B with MRAIC on the shipped patient, as a scene (what `scolio record --run B` draws).
pub fn recorded_scene() -> (
    scolio_studio::scene::Scene,
    scolio_studio::sim::request::RunOutcome,
) {
    use scolio_studio::sim::request::{ControllerKind, RunRequest, run_request};
    use scolio_studio::sim::runs::PaperRun;
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let patient = scolio_studio::scene::load_patient(
        &dir.join(scolio_studio::io::DEFAULT_SCAN),
        &dir.join(scolio_studio::io::DEFAULT_LANDMARKS),
    )
    .unwrap();
    let outcome = run_request(&RunRequest::new(PaperRun::B, ControllerKind::MRAIC)).unwrap();
    (
        scolio_studio::scene::scene_of_run(&patient, &outcome),
        outcome,
    )
}

/// The pairing key the tests' hosts and rigs share (protocol version 2).
pub fn test_security() -> scolio_studio::rig::auth::Security {
    scolio_studio::rig::auth::Security::Paired(scolio_studio::rig::auth::PairingKey::from_bytes(
        [0x5c; 32],
    ))
}

/// That key as a key file in `dir` (`rig.key`, mode 0600, made anew), for the front ends'
/// `--key` and a study's `[live] key`.
pub fn test_key_file(dir: &std::path::Path) -> std::path::PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    let path = dir.join("rig.key");
    let _ = std::fs::remove_file(&path);
    scolio_studio::rig::auth::PairingKey::from_bytes([0x5c; 32])
        .write_new(&path)
        .unwrap();
    path
}

/// The software rig's thread: its report and its final state when it ends.
pub type RigThread = std::thread::JoinHandle<
    std::io::Result<(
        scolio_studio::rig::emulator::EmulatorReport,
        scolio_studio::rig::emulator::RigSim,
    )>,
>;

/// A software rig (`rig`) on its real-time loop over loopback for `seconds`, and a host paired
/// with it under `security` that takes it to be `machine`, waited for until paired (2 s).
/// `before_start` sees the host's socket before the session takes it (an attacker's spoofer is
/// made from it) and its value is returned. Also the rig's address.
pub fn software_rig_session<R>(
    security: scolio_studio::rig::auth::Security,
    rig: scolio_studio::rig::emulator::RigSim,
    machine: scolio_studio::rig::envelope::RigMachine,
    seconds: f64,
    before_start: impl FnOnce(&std::net::UdpSocket) -> R,
) -> (
    scolio_studio::rig::host::LiveSession,
    RigThread,
    std::net::SocketAddr,
    R,
) {
    use std::net::UdpSocket;
    let rig_socket = UdpSocket::bind("127.0.0.1:0").unwrap();
    let host = UdpSocket::bind("127.0.0.1:0").unwrap();
    let (rig_addr, host_addr) = (rig_socket.local_addr().unwrap(), host.local_addr().unwrap());
    let extra = before_start(&host);
    let emulator = scolio_studio::rig::emulator::spawn(
        rig_socket,
        host_addr,
        security.clone(),
        rig,
        scolio_studio::rig::emulator::LinkFaults::default(),
        seconds,
    );
    let live =
        scolio_studio::rig::host::LiveSession::start(host, rig_addr, security, machine, || {})
            .unwrap();
    live.wait_paired(std::time::Duration::from_secs(2)).unwrap();
    (live, emulator, rig_addr, extra)
}
