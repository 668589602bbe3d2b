//! The actor's weights as `actor.safetensors` (Hugging Face's safetensors format, read by
//! PyTorch, JAX and numpy), written into every checkpoint next to the project's own
//! `tensors.bin` (which also holds critics, targets and optimiser state).
//!
//! Tensors are f32 in `torch.nn.Linear`'s layout (weights `[out, in]`, `y = x Wᵀ + b`):
//! `trunk.0.{weight,bias}` and `trunk.0.norm.{weight,bias}` (input layer and its
//! LayerNorm), `trunk.K.{fc1,norm1,fc2,norm2}.{weight,bias}` for the residual blocks
//! `K = 1…`, and the output head split into `mean.{weight,bias}` and
//! `log_std.{weight,bias}` (the raw log σ, before its squashing); a plain-layout actor
//! (no LayerNorm, no residual blocks) has `trunk.K.{weight,bias}` for its hidden layers
//! `K = 0…depth − 1` instead. The header's metadata
//! holds the rest of what a reader needs to recompute the deterministic action
//! ([`crate::actor::Actor::mode`]): dimensions, shape, activation, LayerNorm ε, the
//! output squashing (`tanh`) and the log σ bounds; observations enter unnormalised.

use crate::actor::{LOG_STD_MAX, LOG_STD_MIN};
use crate::agent::Agent;
use crate::nets::{LayerNorm, Layout};
use crate::params::{NamedTensor, snapshot};
use safetensors::Dtype;
use safetensors::tensor::TensorView;
use std::collections::HashMap;

/// The file name inside a checkpoint.
pub const ACTOR_FILE: &str = "actor.safetensors";

/// The forward pass the metadata's `forward` key spells out.
const FORWARD: &str = "h = relu(LN_0(x W_0^T + b_0)); for each block K: \
    h = h + LN_K2(relu(LN_K1(h W_K1^T + b_K1)) W_K2^T + b_K2); \
    mean = h W_mean^T + b_mean; action = tanh(mean); \
    log_std = log_std_min + (log_std_max - log_std_min) * (tanh(h W_log_std^T + b_log_std) + 1) / 2; \
    LN(z) = (z - mean(z)) / sqrt(var(z) + layer_norm_eps) * weight + bias (biased variance)";

/// The same for the plain layout (`layout = "plain"`).
const FORWARD_PLAIN: &str = "h = x; for each hidden layer K = 0..depth-1: \
    h = relu(h W_K^T + b_K); \
    mean = h W_mean^T + b_mean; action = tanh(mean); \
    log_std = log_std_min + (log_std_max - log_std_min) * (tanh(h W_log_std^T + b_log_std) + 1) / 2";

/// `actor.safetensors` of a one-seed `agent` trained on `env` to `step`.
pub fn actor_safetensors(agent: &Agent, env: &str, step: usize) -> Result<Vec<u8>, String> {
    let params = snapshot(&agent.actor);
    let get = |path: &str| member(&params, path);
    let mut out: Vec<(String, Vec<usize>, Vec<f32>)> = Vec::new();
    // A dense layer `[1, in, out]` (columns `cols` of it) in torch's `[out, in]`.
    let mut dense = |name: &str, path: &str, cols: Option<(usize, usize)>| {
        let (w, b) = (
            get(&format!("{path}.weight"))?,
            get(&format!("{path}.bias"))?,
        );
        let (inputs, outputs) = (w.shape[1], w.shape[2]);
        let (from, n) = cols.unwrap_or((0, outputs));
        let weight = (from..from + n)
            .flat_map(|o| (0..inputs).map(move |i| w.values[i * outputs + o]))
            .collect();
        out.push((format!("{name}.weight"), vec![n, inputs], weight));
        out.push((
            format!("{name}.bias"),
            vec![n],
            b.values[from..from + n].to_vec(),
        ));
        Ok::<_, String>(())
    };
    dense("trunk.0", "net.input", None)?;
    let shape = agent.config.actor;
    let plain = shape.layout == Layout::Plain;
    let plain_layers = if plain { shape.hidden_layers() } else { 0 };
    for k in 1..plain_layers {
        dense(
            &format!("trunk.{k}"),
            &format!("net.hidden.{}", k - 1),
            None,
        )?;
    }
    let blocks = shape.blocks();
    for k in 0..blocks {
        dense(
            &format!("trunk.{}.fc1", k + 1),
            &format!("net.blocks.{k}.first"),
            None,
        )?;
        dense(
            &format!("trunk.{}.fc2", k + 1),
            &format!("net.blocks.{k}.second"),
            None,
        )?;
    }
    let a = agent.action_dim;
    dense("mean", "net.output", Some((0, a)))?;
    dense("log_std", "net.output", Some((a, a)))?;
    let mut norm = |name: &str, path: &str| {
        for (to, from) in [("weight", "gamma"), ("bias", "beta")] {
            let t = get(&format!("{path}.{from}"))?;
            out.push((
                format!("{name}.{to}"),
                vec![t.values.len()],
                t.values.clone(),
            ));
        }
        Ok::<_, String>(())
    };
    if !plain {
        norm("trunk.0.norm", "net.input_norm")?;
    }
    for k in 0..blocks {
        norm(
            &format!("trunk.{}.norm1", k + 1),
            &format!("net.blocks.{k}.first_norm"),
        )?;
        norm(
            &format!("trunk.{}.norm2", k + 1),
            &format!("net.blocks.{k}.second_norm"),
        )?;
    }
    let inputs = get("net.input.weight")?.shape[1];
    let mut embed = 0;
    if agent.online.embedding.is_some() {
        let table = snapshot(&agent.online)
            .into_iter()
            .find(|t| t.path.starts_with("embedding."))
            .ok_or("the agent's task embedding has no table")?;
        embed = table.shape[1];
        out.push(("task_embedding.weight".into(), table.shape, table.values));
    }
    if let Some(m) = &agent.action_masks {
        out.push(("action_mask".into(), vec![m.len() / a, a], m.clone()));
    }
    let meta = [
        ("format", "successrl-actor/1".to_string()),
        ("env", env.into()),
        ("step", step.to_string()),
        ("rule", agent.config.rule.to_string()),
        ("obs_dim", (inputs - embed).to_string()),
        ("action_dim", a.to_string()),
        ("width", agent.config.actor.width.to_string()),
        ("depth", agent.config.actor.depth.to_string()),
        ("layout", if plain { "plain" } else { "residual" }.into()),
        ("residual_blocks", blocks.to_string()),
        ("activation", "relu".into()),
        ("layer_norm", (!plain).to_string()),
        ("layer_norm_eps", LayerNorm::EPSILON.to_string()),
        ("output_squashing", "tanh".into()),
        ("log_std_min", LOG_STD_MIN.to_string()),
        ("log_std_max", LOG_STD_MAX.to_string()),
        ("observation_normalisation", "none".into()),
        (
            "weight_layout",
            "[out, in] (torch.nn.Linear: y = x W^T + b)".into(),
        ),
        (
            "matmul_precision",
            format!("{:?}", agent.config.matmul_precision).to_lowercase(),
        ),
        ("task_embedding_dim", embed.to_string()),
        (
            "task_embedding",
            "multitask actors: row `task` of task_embedding.weight, divided by max(1, its \
             norm), is appended to the observation; the action is multiplied by row `task` \
             of action_mask"
                .into(),
        ),
        (
            "forward",
            if plain { FORWARD_PLAIN } else { FORWARD }.into(),
        ),
    ];
    let metadata: HashMap<String, String> =
        meta.into_iter().map(|(k, v)| (k.to_string(), v)).collect();
    let bytes: Vec<Vec<u8>> = out
        .iter()
        .map(|(_, _, v)| v.iter().flat_map(|x| x.to_le_bytes()).collect())
        .collect();
    let views = out
        .iter()
        .zip(&bytes)
        .map(|((name, shape, _), b)| {
            TensorView::new(Dtype::F32, shape.clone(), b)
                .map(|v| (name.clone(), v))
                .map_err(|e| format!("{name}: {e}"))
        })
        .collect::<Result<Vec<_>, _>>()?;
    let bytes = safetensors::serialize(views, Some(metadata)).map_err(|e| e.to_string())?;
    canonical_header(bytes)
}

/// The one-member parameter `path` of `params`.
fn member<'a>(params: &'a [NamedTensor], path: &str) -> Result<&'a NamedTensor, String> {
    let t = params
        .iter()
        .find(|t| t.path == path)
        .ok_or_else(|| format!("the actor has no parameter {path}"))?;
    match t.shape.first() {
        Some(1) => Ok(t),
        _ => Err(format!(
            "{path} has shape {:?}: only a one-seed actor is exported",
            t.shape
        )),
    }
}

/// The file with its JSON header's keys in sorted order. safetensors writes the metadata
/// from a `HashMap`, whose order changes from one map to the next, and a checkpoint's
/// bytes must not (a resumed run ends bit-identical to an uninterrupted one). The same
/// keys and values in another order take the same bytes, so the data offsets stand.
fn canonical_header(mut bytes: Vec<u8>) -> Result<Vec<u8>, String> {
    use std::collections::BTreeMap;
    let bad = || "safetensors wrote a header it cannot read back".to_string();
    let n = u64::from_le_bytes(
        bytes
            .get(..8)
            .ok_or_else(bad)?
            .try_into()
            .map_err(|_| bad())?,
    ) as usize;
    let header = bytes.get(8..8 + n).ok_or_else(bad)?;
    let parsed: BTreeMap<String, serde_json::Value> =
        serde_json::from_slice(header).map_err(|e| format!("{}: {e}", bad()))?;
    let sorted: BTreeMap<&String, serde_json::Value> = parsed
        .iter()
        .map(|(k, v)| {
            // `__metadata__` (strings) and each tensor's entry, keys sorted too.
            let inner: Option<BTreeMap<String, serde_json::Value>> =
                serde_json::from_value(v.clone()).ok();
            (k, inner.map_or(v.clone(), |m| serde_json::json!(m)))
        })
        .collect();
    let mut text = serde_json::to_string(&sorted).map_err(|e| e.to_string())?;
    if text.len() > n {
        return Err(bad());
    }
    // safetensors pads the header with spaces (8-byte alignment of the data).
    text.extend(std::iter::repeat_n(' ', n - text.len()));
    bytes[8..8 + n].copy_from_slice(text.as_bytes());
    Ok(bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn file() -> Vec<u8> {
        let data: Vec<u8> = [1.0f32, 2.0, 3.0]
            .iter()
            .flat_map(|x| x.to_le_bytes())
            .collect();
        let view = TensorView::new(Dtype::F32, vec![3], &data).unwrap();
        let meta: HashMap<String, String> = (0..20)
            .map(|i| (format!("key{i}"), format!("value {i}")))
            .collect();
        let bytes = safetensors::serialize([("b", view.clone()), ("a", view)], Some(meta));
        canonical_header(bytes.unwrap()).unwrap()
    }

    /// The bytes are the same however the metadata map iterates, and still read back.
    #[test]
    fn the_header_is_canonical_and_readable() {
        let first = file();
        for _ in 0..5 {
            assert_eq!(file(), first);
        }
        let (_, meta) = safetensors::SafeTensors::read_metadata(&first).unwrap();
        assert_eq!(meta.metadata().as_ref().unwrap()["key7"], "value 7");
        let st = safetensors::SafeTensors::deserialize(&first).unwrap();
        let a = st.tensor("a").unwrap();
        assert_eq!(a.shape(), [3]);
        assert_eq!(&a.data()[4..8], 2.0f32.to_le_bytes());
    }
}
