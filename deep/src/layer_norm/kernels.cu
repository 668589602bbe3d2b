// The fused LayerNorm's CUDA kernels (compiled by NVRTC at their first launch; see
// cuda.rs), over contiguous f32 rows `x` [E, B, W] with each member's gain and offset
// [E, 1, W]. One warp normalises one row (its two sums reduced by shuffles, the same
// butterfly in every lane, so every lane holds the same sum and the order is fixed).
//
// Forward: y = (x - mu) / sqrt(var + eps) * gamma + beta, then ReLU(y) if `relu`
// (burn's `mask_fill(y <= 0, 0)`: a NaN passes), mu and r = 1/sqrt(var + eps) per row.
// Backward (Ba, Kiros and Hinton, 2016, biased variance): with xhat = (x - mu) r,
// d = dL/dy (zeroed where the ReLU's output is <= 0) and g = d gamma,
//   dL/dx = r (g - mean(g) - xhat mean(g xhat)),
//   dL/dgamma = sum_rows d xhat,  dL/dbeta = sum_rows d.
// The parameter gradients are summed inside the backward kernel: each block sums its own
// rows' columns in row order into one partial row, and `param_sums` adds the blocks'
// partial rows in block order (a fixed order, so the sums repeat bit for bit), instead of
// writing `d xhat` and `d` as two full tensors for a column-sum kernel to read back.

#define WARPS 8

__device__ __forceinline__ float warp_sum(float v) {
  for (int offset = 16; offset > 0; offset >>= 1) {
    v += __shfl_xor_sync(0xffffffffu, v, offset);
  }
  return v;
}

// One warp a row of the E*B rows; blockDim.x = 32 * WARPS.
extern "C" __global__ void successrl_layer_norm_forward(
    const float* __restrict__ x, const float* __restrict__ gamma,
    const float* __restrict__ beta, float* __restrict__ y, float* __restrict__ mean,
    float* __restrict__ rstd, unsigned rows, unsigned total_rows, unsigned width,
    float epsilon, int relu) {
  const unsigned lane = threadIdx.x & 31u;
  const unsigned row = blockIdx.x * WARPS + (threadIdx.x >> 5);
  if (row >= total_rows) return;
  const size_t member = row / rows;
  const float* xr = x + (size_t)row * width;
  const float* g = gamma + member * width;
  const float* b = beta + member * width;
  float* yr = y + (size_t)row * width;
  float s = 0.0f;
  for (unsigned w = lane; w < width; w += 32) s += xr[w];
  const float mu = warp_sum(s) / (float)width;
  float q = 0.0f;
  for (unsigned w = lane; w < width; w += 32) {
    const float c = xr[w] - mu;
    q += c * c;
  }
  const float sd = sqrtf(warp_sum(q) / (float)width + epsilon);
  for (unsigned w = lane; w < width; w += 32) {
    float v = (xr[w] - mu) / sd * g[w] + b[w];
    if (relu && v <= 0.0f) v = 0.0f;
    yr[w] = v;
  }
  if (lane == 0) {
    mean[row] = mu;
    rstd[row] = 1.0f / sd;
  }
}

// `dL/dy` of one element, masked by the ReLU's output where there was one.
__device__ __forceinline__ float masked(const float* dy, const float* y, size_t i, int relu) {
  const float d = dy[i];
  return (relu && y[i] <= 0.0f) ? 0.0f : d;
}

// Block (group, member) takes rows [group * per_block, ...) of one member: a warp a row
// for dx, then (with `params`) a thread a column for the block's partial sums of d xhat
// and d, into partial_gamma / partial_beta [E, groups, W]. `y` is read only with `relu`.
extern "C" __global__ void successrl_layer_norm_backward(
    const float* __restrict__ x, const float* __restrict__ gamma,
    const float* __restrict__ mean, const float* __restrict__ rstd,
    const float* __restrict__ dy, const float* __restrict__ y, float* __restrict__ dx,
    float* __restrict__ partial_gamma, float* __restrict__ partial_beta, unsigned rows,
    unsigned width, unsigned per_block, int relu, int params) {
  const unsigned member = blockIdx.y, group = blockIdx.x, groups = gridDim.x;
  const unsigned first = group * per_block;
  const unsigned end = min(first + per_block, rows);
  const unsigned lane = threadIdx.x & 31u;
  const float* g = gamma + (size_t)member * width;
  const float inv_width = 1.0f / (float)width;
  for (unsigned b = first + (threadIdx.x >> 5); b < end; b += WARPS) {
    const size_t r_index = (size_t)member * rows + b;
    const size_t off = r_index * width;
    const float mu = mean[r_index], r = rstd[r_index];
    float a = 0.0f, c = 0.0f;
    for (unsigned w = lane; w < width; w += 32) {
      const float xhat = (x[off + w] - mu) * r;
      const float gd = masked(dy, y, off + w, relu) * g[w];
      a += gd;
      c += gd * xhat;
    }
    const float mean_g = warp_sum(a) * inv_width;
    const float mean_gx = warp_sum(c) * inv_width;
    for (unsigned w = lane; w < width; w += 32) {
      const float xhat = (x[off + w] - mu) * r;
      const float gd = masked(dy, y, off + w, relu) * g[w];
      dx[off + w] = r * (gd - mean_g - xhat * mean_gx);
    }
  }
  if (!params) return;
  for (unsigned w = threadIdx.x; w < width; w += blockDim.x) {
    float sg = 0.0f, sb = 0.0f;
    for (unsigned b = first; b < end; ++b) {
      const size_t r_index = (size_t)member * rows + b;
      const size_t i = r_index * width + w;
      const float d = masked(dy, y, i, relu);
      sg += d * ((x[i] - mean[r_index]) * rstd[r_index]);
      sb += d;
    }
    const size_t p = ((size_t)member * groups + group) * width + w;
    partial_gamma[p] = sg;
    partial_beta[p] = sb;
  }
}

// dgamma, dbeta [E, 1, W]: the sums of the backward blocks' partial rows [E, groups, W],
// in block order; a thread a column.
extern "C" __global__ void successrl_layer_norm_param_sums(
    const float* __restrict__ partial_gamma, const float* __restrict__ partial_beta,
    float* __restrict__ dgamma, float* __restrict__ dbeta, unsigned members, unsigned groups,
    unsigned width) {
  const unsigned i = blockIdx.x * blockDim.x + threadIdx.x;
  if (i >= members * width) return;
  const size_t member = i / width, w = i % width;
  float sg = 0.0f, sb = 0.0f;
  for (unsigned k = 0; k < groups; ++k) {
    const size_t p = (member * groups + k) * width + w;
    sg += partial_gamma[p];
    sb += partial_beta[p];
  }
  dgamma[i] = sg;
  dbeta[i] = sb;
}
