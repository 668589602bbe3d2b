//! A population: `seeds` independent agents as blocks of one batched agent, seed `g`'s
//! rows the `g`-th block of every batch and its tasks numbered `g·tasks + task` (the rows
//! of the stacked temperatures and embeddings).

use crate::replay::Batch;
use burn::tensor::Tensor;
use std::borrow::Cow;

/// Per-seed means `[G]` of rows `[G·B]` (seed `g` the `g`-th block); one seed: the mean.
pub(super) fn seed_means(rows: Tensor<1>, seeds: usize) -> Tensor<1> {
    match seeds {
        1 => rows.mean(),
        g => {
            let n = rows.dims()[0];
            rows.reshape([g, n / g]).mean_dim(1).reshape([g])
        }
    }
}

/// The population's objective: the sum of the seeds' losses `[G]` (one seed: its loss).
pub(super) fn total(per_seed: Tensor<1>) -> Tensor<1> {
    match per_seed.dims()[0] {
        1 => per_seed,
        _ => per_seed.sum(),
    }
}

/// The seeds' batches as one (`tasks` tasks per seed): one seed's batch as it is; several
/// seeds' rows in one batch, tasks renumbered.
pub(super) fn joined(batches: &[Batch], tasks: u32) -> Cow<'_, Batch> {
    match batches {
        [one] => Cow::Borrowed(one),
        _ => Cow::Owned(
            batches
                .iter()
                .enumerate()
                .map(|(g, b)| {
                    let mut b = b.clone();
                    b.task.iter_mut().for_each(|t| *t += g as u32 * tasks);
                    b
                })
                .reduce(Batch::concat)
                .expect("a population has seeds"),
        ),
    }
}
