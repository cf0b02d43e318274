//! Runs simulations off the UI thread. Every request carries a generation number; the worker
//! always takes the newest request waiting (older queued ones are dropped unrun), and the UI
//! keeps only a result whose generation is the latest it asked for, so a stale run never shows.

use crate::model::coupled_torso::CoupledTorso;
use crate::model::machine::Exoskeleton;
use crate::scene::{PatientModel, Scene, scene_of_machine_run, scene_of_run};
use crate::sim::machine_runs::{MachineRunOutcome, MachineRunRequest, run_machine};
use crate::sim::request::{RunOutcome, RunRequest, run_request};
use std::sync::Arc;
use std::sync::mpsc::{Receiver, Sender, channel};
use std::time::{Duration, Instant};

/// What to run: one SGP's closed loop, or the whole machine's.
pub enum Request {
    Single(Box<RunRequest>),
    /// The machine on the request's run, or on `on` (a named trajectory: a plan's session), with
    /// the request's controllers.
    Machine {
        request: Box<MachineRunRequest>,
        machine: Arc<(Exoskeleton, Option<CoupledTorso>)>,
        on: Option<(String, Box<crate::model::machine::MachineTrajectory>)>,
    },
}

pub struct Job {
    pub generation: u64,
    pub request: Request,
    pub patient: Arc<PatientModel>,
}

impl Job {
    /// Run the request and draw its scene on the job's patient.
    fn run(&self) -> Result<Finished, String> {
        match &self.request {
            Request::Single(req) => run_request(req).map(|outcome| {
                let scene = scene_of_run(&self.patient, &outcome);
                (Outcome::Single(Box::new(outcome)), scene)
            }),
            Request::Machine {
                request,
                machine,
                on,
            } => {
                let (ex, torso) = (&machine.0, machine.1.as_ref());
                let run = match on {
                    None => run_machine(ex, torso, request),
                    Some((name, trajectory)) => crate::sim::machine_runs::run_machine_on(
                        ex,
                        torso,
                        request,
                        name.clone(),
                        (**trajectory).clone(),
                    ),
                };
                run.map(|m| {
                    let scene = scene_of_machine_run(&self.patient, ex, torso, &m.result);
                    (Outcome::Machine(Box::new(m)), scene)
                })
            }
        }
    }
}

/// What a finished run is: one SGP's, or the machine's (the studio shows one SGP's view of it).
pub enum Outcome {
    Single(Box<RunOutcome>),
    Machine(Box<MachineRunOutcome>),
}

/// A finished run and its scene.
pub type Finished = (Outcome, Scene);

pub struct Done {
    pub generation: u64,
    pub result: Result<Finished, String>,
    /// Time from the request being queued to the result being ready.
    pub latency: Duration,
}

pub struct Worker {
    jobs: Sender<(Job, Instant)>,
    done: Receiver<Done>,
    latest: u64,
    /// The generation shown now.
    pub shown: u64,
}

impl Worker {
    /// `wake` is called when a result is ready (the UI's repaint request).
    pub fn spawn(wake: impl Fn() + Send + 'static) -> Self {
        let (jobs, job_rx) = channel::<(Job, Instant)>();
        let (done_tx, done) = channel();
        std::thread::Builder::new()
            .name("scolio-sim".into())
            .spawn(move || {
                while let Ok(mut next) = job_rx.recv() {
                    // Skip to the newest request: the ones before it are stale.
                    while let Ok(newer) = job_rx.try_recv() {
                        next = newer;
                    }
                    let (job, queued) = next;
                    let result = job.run();
                    let sent = done_tx.send(Done {
                        generation: job.generation,
                        result,
                        latency: queued.elapsed(),
                    });
                    wake();
                    if sent.is_err() {
                        break;
                    }
                }
            })
            .expect("the simulation thread starts");
        Self {
            jobs,
            done,
            latest: 0,
            shown: 0,
        }
    }

    /// Queue a run; returns its generation.
    pub fn submit(&mut self, request: Request, patient: Arc<PatientModel>) -> u64 {
        self.latest += 1;
        let job = Job {
            generation: self.latest,
            request,
            patient,
        };
        // A closed channel means the thread died; the next poll reports nothing new.
        let _ = self.jobs.send((job, Instant::now()));
        self.latest
    }

    /// The newest finished run, if it is the latest asked for (stale ones are dropped).
    pub fn poll(&mut self) -> Option<Done> {
        let mut fresh = None;
        while let Ok(done) = self.done.try_recv() {
            if done.generation == self.latest {
                fresh = Some(done);
            }
        }
        if let Some(d) = &fresh {
            self.shown = d.generation;
        }
        fresh
    }

    /// A run is queued or running that is newer than the one shown.
    pub fn busy(&self) -> bool {
        self.latest != self.shown
    }

    /// Wait for the latest run (tests and the screenshot mode).
    pub fn wait(&mut self, timeout: Duration) -> Option<Done> {
        let until = Instant::now() + timeout;
        while Instant::now() < until {
            match self.done.recv_timeout(Duration::from_millis(5)) {
                Ok(done) if done.generation == self.latest => {
                    self.shown = done.generation;
                    return Some(done);
                }
                _ => {}
            }
        }
        None
    }
}
