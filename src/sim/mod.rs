//! Runs over time built on the model core: the inverse-dynamics analysis of a trajectory, and
//! the closed loop (plant, environment, noise, the controller's perturbed model, the paper's
//! runs B-D).

pub mod channels;
pub mod closed_loop;
pub mod contact;
pub mod inverse_dynamics_run;
pub mod limits;
pub mod machine_band;
pub mod machine_inverse_dynamics;
pub mod machine_loop;
pub mod machine_runs;
pub mod noise;
pub mod perturb;
pub mod plant;
pub mod request;
pub mod runs;
pub mod settings;
pub mod stages;
pub mod summary;
