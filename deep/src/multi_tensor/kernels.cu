// Multi-tensor kernels of the optimiser step (successrl, deep/src/multi_tensor): each
// launch works on up to SEGMENTS tensors whose addresses and lengths travel in the
// kernel's parameters (as PyTorch's multi_tensor_apply does), one block per CHUNK
// elements of a tensor. The arithmetic repeats burn's composed step operation by
// operation, each rounded on its own (the __f*_rn intrinsics forbid contracting a product
// and a sum into an FMA), so Adam's and Polyak's results equal the composed ones bit for
// bit; only the gradient norm sums in another order.

#define SEGMENTS 48
#define SUMS 256
#define CHUNK 4096
#define THREADS 256

struct SquareTable {
    const float* x[SEGMENTS];
    unsigned int len[SEGMENTS];
    unsigned int first_block[SEGMENTS + 1];
    unsigned int count;
    unsigned int first_partial;
};

struct SegmentTable {
    unsigned int first_partial[SUMS + 1];
    unsigned int count;
    unsigned int first_segment;
};

struct AdamTable {
    float* p[SEGMENTS];
    const float* g[SEGMENTS];
    unsigned int moment[SEGMENTS];
    unsigned int len[SEGMENTS];
    unsigned int group[SEGMENTS];
    unsigned int first_block[SEGMENTS + 1];
    unsigned int count;
};

struct LerpTable {
    float* target[SEGMENTS];
    const float* online[SEGMENTS];
    unsigned int len[SEGMENTS];
    unsigned int first_block[SEGMENTS + 1];
    unsigned int count;
};

// The segment of table t whose blocks include block b: first_block[s] <= b <
// first_block[s + 1] (inlined, so that the table is read from the parameters in place).
template <typename Table>
__device__ __forceinline__ unsigned int segment_of(const Table& t, unsigned int b) {
    unsigned int lo = 0, hi = t.count;
    while (hi - lo > 1) {
        unsigned int mid = (lo + hi) / 2;
        if (t.first_block[mid] <= b) lo = mid; else hi = mid;
    }
    return lo;
}

// Block b's chunk of table t: its segment s, first element start and length n.
template <typename Table>
__device__ __forceinline__ void chunk_of(
    const Table& t, unsigned int b, unsigned int& s, unsigned int& start, unsigned int& n) {
    s = segment_of(t, b);
    start = (b - t.first_block[s]) * CHUNK;
    n = min((unsigned int)CHUNK, t.len[s] - start);
}

// The block's sum of each thread's v, in a fixed order (a tree over shared memory).
__device__ float block_sum(float v) {
    __shared__ float s[THREADS];
    s[threadIdx.x] = v;
    __syncthreads();
    for (unsigned int w = THREADS / 2; w > 0; w >>= 1) {
        if (threadIdx.x < w) s[threadIdx.x] = __fadd_rn(s[threadIdx.x], s[threadIdx.x + w]);
        __syncthreads();
    }
    return s[0];
}

// partials[first_partial + b] = the sum of squares of block b's chunk.
extern "C" __global__ void successrl_multi_tensor_square_sums(SquareTable t, float* partials) {
    unsigned int s, start, n;
    chunk_of(t, blockIdx.x, s, start, n);
    const float* x = t.x[s] + start;
    float acc = 0.0f;
    for (unsigned int i = threadIdx.x; i < n; i += THREADS) {
        float v = x[i];
        acc = __fadd_rn(acc, __fmul_rn(v, v));
    }
    float total = block_sum(acc);
    if (threadIdx.x == 0) partials[t.first_partial + blockIdx.x] = total;
}

// squares[first_segment + s] = the sum of segment s's partials (one block per segment).
extern "C" __global__ void successrl_multi_tensor_segment_sums(
    SegmentTable t, const float* partials, float* squares) {
    unsigned int s = blockIdx.x;
    float acc = 0.0f;
    for (unsigned int i = t.first_partial[s] + threadIdx.x; i < t.first_partial[s + 1]; i += THREADS)
        acc = __fadd_rn(acc, partials[i]);
    float total = block_sum(acc);
    if (threadIdx.x == 0) squares[t.first_segment + s] = total;
}

// Each group's clip coefficient min(1, max / (||g|| + 1e-6)) (torch.nn.utils.clip_grad_norm_)
// from squares laid out [parameter, group]; one block per group.
extern "C" __global__ void successrl_multi_tensor_clip(
    const float* squares, unsigned int params, unsigned int groups, float max_norm,
    float* coefficients) {
    unsigned int g = blockIdx.x;
    float acc = 0.0f;
    for (unsigned int p = threadIdx.x; p < params; p += THREADS)
        acc = __fadd_rn(acc, squares[p * groups + g]);
    float total = block_sum(acc);
    if (threadIdx.x == 0) {
        float r = __frcp_rn(__fadd_rn(__fsqrt_rn(total), 1e-6f));
        float c = __fmul_rn(r, max_norm);
        coefficients[g] = c > 1.0f ? 1.0f : c;  // a NaN norm stays NaN
    }
}

// Adam as torch.optim.Adam computes it, on the (clipped) gradient:
// m = b1 m + (1 - b1) g, v = b2 v + (1 - b2) g^2,
// p -= (lr / (1 - b1^t)) m / (sqrt(v) / sqrt(1 - b2^t) + eps);
// corrections = [lr / (1 - b1^t), sqrt(1 - b2^t)], coefficients null without clipping.
extern "C" __global__ void successrl_multi_tensor_adam(
    AdamTable t, float* m, float* v, const float* corrections, const float* coefficients,
    float b1, float one_minus_b1, float b2, float one_minus_b2, float eps) {
    unsigned int s, start, n;
    chunk_of(t, blockIdx.x, s, start, n);
    float* p = t.p[s] + start;
    const float* g = t.g[s] + start;
    unsigned int moment = t.moment[s] + start;
    float step = corrections[0], root = corrections[1];
    float coefficient = coefficients ? coefficients[t.group[s]] : 1.0f;
    for (unsigned int i = threadIdx.x; i < n; i += THREADS) {
        float gi = g[i];
        if (coefficients) gi = __fmul_rn(gi, coefficient);
        float mi = __fadd_rn(__fmul_rn(m[moment + i], b1), __fmul_rn(gi, one_minus_b1));
        float vi = __fadd_rn(__fmul_rn(v[moment + i], b2), __fmul_rn(__fmul_rn(gi, gi), one_minus_b2));
        m[moment + i] = mi;
        v[moment + i] = vi;
        float denom = __fadd_rn(__fdiv_rn(__fsqrt_rn(vi), root), eps);
        p[i] = __fsub_rn(p[i], __fmul_rn(__fdiv_rn(mi, denom), step));
    }
}

// Polyak averaging target = (1 - tau) target + tau online.
extern "C" __global__ void successrl_multi_tensor_lerp(LerpTable t, float keep, float tau) {
    unsigned int s, start, n;
    chunk_of(t, blockIdx.x, s, start, n);
    float* x = t.target[s] + start;
    const float* o = t.online[s] + start;
    for (unsigned int i = threadIdx.x; i < n; i += THREADS)
        x[i] = __fadd_rn(__fmul_rn(x[i], keep), __fmul_rn(o[i], tau));
}
