//! Runs over time built on the model core. This part: the inverse-dynamics analysis of a
//! desired trajectory (the paper's run A). The closed-loop plant arrives with the control issue.

pub mod inverse_dynamics_run;
