//! `kphi theory`: the MALT curve K_φ(φ) and its inverse.

use super::*;

pub(super) fn theory(what: TheoryCommand) -> anyhow::Result<i32> {
    use crate::analysis::malt;
    match what {
        TheoryCommand::K { phi_deg } => match malt::k_of_phi_deg(phi_deg) {
            Ok(k) => {
                println!("K_phi(phi = {phi_deg} deg), MALT eqs 10-11 with lengths in units of R:");
                println!("{k:.12}");
                Ok(0)
            }
            Err(e) => {
                eprintln!("error: --phi-deg {phi_deg}: {e}");
                Ok(2)
            }
        },
        TheoryCommand::Phi { k } => match malt::phi_of_k_deg(k) {
            Ok(phi) => {
                println!("phi (deg) for K_phi = {k}, inverse of MALT eqs 10-11:");
                println!("{phi:.12}");
                Ok(0)
            }
            Err(e) => {
                eprintln!("error: --k {k}: {e}");
                Ok(2)
            }
        },
        TheoryCommand::Curve { step_deg } => {
            if !(step_deg > 0.0 && step_deg <= malt::MAX_PHI_DEG) {
                eprintln!(
                    "error: --step-deg {step_deg}: must be in (0, {}]",
                    malt::MAX_PHI_DEG
                );
                return Ok(2);
            }
            println!("phi_deg,k_phi");
            let mut phi = 0.0;
            while phi <= malt::MAX_PHI_DEG + 1e-9 {
                println!(
                    "{phi},{:.12}",
                    malt::k_of_phi_deg(phi.min(malt::MAX_PHI_DEG))?
                );
                phi += step_deg;
            }
            Ok(0)
        }
    }
}
