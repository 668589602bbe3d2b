//! The TD (MSE) target of Eq. (2): `r + γ(1 − d) V̄(s')`, and its `n`-step form.

/// `n`-step TD target `Σ_{k<j} γ^k r_k + γ^j (1 − d) V̄(s_j)`, where `j = rewards.len()`
/// and `d = terminal` says whether `s_j` is terminal (then `V(s_j) = 0`, Section 3).
/// A segment cut short by a terminal state simply has fewer rewards.
pub fn td_n_step(rewards: &[f64], terminal: bool, next_value: f64, gamma: f64) -> f64 {
    let mut discount = 1.0;
    let mut total = 0.0;
    for &r in rewards {
        total += discount * r;
        discount *= gamma;
    }
    if terminal {
        total
    } else {
        total + discount * next_value
    }
}

/// One-step TD target `r + γ(1 − d) V̄(s')`.
pub fn td_target(reward: f64, terminal: bool, next_value: f64, gamma: f64) -> f64 {
    td_n_step(&[reward], terminal, next_value, gamma)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_step_and_n_step_agree_with_the_definition() {
        assert_eq!(td_target(1.0, false, 10.0, 0.9), 1.0 + 0.9 * 10.0);
        assert_eq!(td_target(1.0, true, 10.0, 0.9), 1.0);
        let y = td_n_step(&[1.0, 2.0, 3.0], false, 4.0, 0.5);
        assert_eq!(y, 1.0 + 0.5 * 2.0 + 0.25 * 3.0 + 0.125 * 4.0);
    }
}
