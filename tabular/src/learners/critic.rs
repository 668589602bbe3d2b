//! A critic: a rule's head on an approximator, trained by SGD on the rule's loss to its
//! bootstrapped target (read from a periodically refreshed target copy).

use super::approx::{Approximation, Approximator, build};
use super::rule::{Ctx, Next, Rule, Target};

/// A critic for `states × actions`.
pub struct Critic {
    pub rule: Rule,
    pub ctx: Ctx,
    online: Box<dyn Approximator>,
    /// `None`: bootstrap from the online parameters (a target period of 1).
    target: Option<Box<dyn Approximator>>,
    target_period: usize,
    updates: usize,
    /// Updates whose β-KL target concentration sat at `ν_floor` (since the last reset).
    pub floor_hits: usize,
    /// Targets formed (since the last reset).
    pub targets_formed: usize,
    out: Vec<f64>,
    next_outs: Vec<f64>,
    grad: Vec<f64>,
}

/// One possible next state of a transition, weighted (1 for a sampled transition,
/// `P(s'|s,a)` for an expected update).
#[derive(Clone, Copy, Debug)]
pub struct Branch<'a> {
    pub weight: f64,
    pub next_state: usize,
    pub terminal: bool,
    /// Next-action weights `π(·|s')` for the bootstrap.
    pub next_policy: &'a [f64],
}

impl Critic {
    /// A critic whose every `(s, a)` starts at the rule's neutral output: `V = 0` (TD),
    /// `P = 1/2` (Ps⁺, β-KL with `α = β = softplus(0)`), uniform bins.
    pub fn new(
        rule: Rule,
        ctx: Ctx,
        approximation: Approximation,
        (states, actions): (usize, usize),
        target_period: usize,
        seed: u64,
    ) -> Self {
        let k = rule.outputs();
        let online = build(approximation, states, actions, &vec![0.0; k], seed);
        let target = (target_period > 1).then(|| online.boxed_clone());
        Self {
            rule,
            ctx,
            online,
            target,
            target_period: target_period.max(1),
            updates: 0,
            floor_hits: 0,
            targets_formed: 0,
            out: vec![0.0; k],
            next_outs: vec![0.0; k * actions],
            grad: vec![0.0; k],
        }
    }

    /// Raw outputs at `(s, a)`.
    pub fn outputs(&self, s: usize, a: usize) -> Vec<f64> {
        let mut out = vec![0.0; self.rule.outputs()];
        self.online.forward(s, a, &mut out);
        out
    }
    /// `V̂(s, a)`.
    pub fn value(&self, s: usize, a: usize) -> f64 {
        self.rule.value(&self.outputs(s, a), self.ctx)
    }
    /// `P̂(s⁺|s, a)`.
    pub fn success(&self, s: usize, a: usize) -> f64 {
        self.rule.success(&self.outputs(s, a), self.ctx)
    }
    /// What the actor ascends at `(s, a)`.
    pub fn actor_readout(&self, s: usize, a: usize) -> f64 {
        self.rule.actor_readout(&self.outputs(s, a), self.ctx)
    }
    /// One SGD step at `(s, a)` with reward `reward` on the loss averaged over
    /// `branches` (weights summing to 1); returns that loss.
    pub fn update(&mut self, s: usize, a: usize, reward: f64, branches: &[Branch], lr: f64) -> f64 {
        let k = self.rule.outputs();
        self.online.forward(s, a, &mut self.out);
        self.grad.iter_mut().for_each(|g| *g = 0.0);
        let mut loss = 0.0;
        for b in branches {
            let source = self.target.as_deref().unwrap_or(self.online.as_ref());
            for (a_next, chunk) in self.next_outs.chunks_mut(k).enumerate() {
                if b.next_policy[a_next] > 0.0 {
                    source.forward(b.next_state, a_next, chunk);
                }
            }
            let next: Next = self.rule.next(&self.next_outs, b.next_policy, self.ctx);
            let target = self.rule.target(reward, b.terminal, &next, self.ctx);
            if let Target::Beta { at_floor, .. } = target {
                self.floor_hits += usize::from(at_floor);
            }
            self.targets_formed += 1;
            loss += b.weight * self.rule.loss(&self.out, &target, b.weight, &mut self.grad);
        }
        self.online.backward(s, a, &self.grad, lr);
        self.updates += 1;
        if let Some(t) = &mut self.target
            && self.updates.is_multiple_of(self.target_period)
        {
            t.params_mut().copy_from_slice(self.online.params());
        }
        loss
    }
}
