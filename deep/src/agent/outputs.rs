//! What an update leaves on the device for the host to read, and what a recorded update
//! graph returns on every replay.

use crate::params::GradSquares;
use burn::tensor::Tensor;

/// `[critic loss, actor loss, mean α, entropy, value (, β-KL floor fraction)]` and each
/// optimiser's gradient squares.
#[derive(Clone)]
pub(super) struct Outputs {
    pub(super) scalars: Tensor<1>,
    pub(super) squares: [GradSquares; 3],
}
