/* solve.cl — radiosity iteration over a sparse (CSR) form-factor matrix, RGB in float4.
 *
 * Why: one Jacobi sweep B' = E + rho * (F B) is a sparse gather, bound by reading F. One
 * work-item per row sums its row in a FIXED order (no atomics, no reductions across
 * work-items), so the same F and B give bit-identical results on every run. PoCL does not
 * vectorise loops across work-items, so the row loop takes 8 entries per step (vload8) into
 * float16 accumulators (the colour channels share each read of F). Never build with -cl-fast-relaxed-math.
 *
 * Buffers: row_ptr (n+1) int, cols (nnz) int, vals (nnz) float; colours are float4 (w unused).
 */

inline float4 row_gather(global const int* row_ptr, global const int* cols, global const float* vals,
                         global const float4* X, int i)
{
    int k = row_ptr[i];
    const int end = row_ptr[i + 1];
    /* 8 entries per step: two float16 accumulators hold 4 entries x RGBA each, so each step is
     * two 16-wide multiply-adds (measured ~1.5-2x faster than float4 steps on PoCL/AVX-512) */
    float16 acc0 = (float16)(0.0f), acc1 = (float16)(0.0f);
    for (; k + 8 <= end; k += 8) {
        const int8 c = vload8(0, cols + k);
        const float8 f = vload8(0, vals + k);
        const float16 x0 = (float16)(X[c.s0], X[c.s1], X[c.s2], X[c.s3]);
        const float16 x1 = (float16)(X[c.s4], X[c.s5], X[c.s6], X[c.s7]);
        const float16 f0 = (float16)(f.s0, f.s0, f.s0, f.s0, f.s1, f.s1, f.s1, f.s1,
                                     f.s2, f.s2, f.s2, f.s2, f.s3, f.s3, f.s3, f.s3);
        const float16 f1 = (float16)(f.s4, f.s4, f.s4, f.s4, f.s5, f.s5, f.s5, f.s5,
                                     f.s6, f.s6, f.s6, f.s6, f.s7, f.s7, f.s7, f.s7);
        acc0 += f0 * x0;
        acc1 += f1 * x1;
    }
    const float16 a = acc0 + acc1;
    float4 acc = (a.s0123 + a.s4567) + (a.s89ab + a.scdef);
    for (; k < end; ++k)
        acc += vals[k] * X[cols[k]];
    return acc;
}

/* Y = F X (irradiance gathered from exitances X). */
kernel void csr_gather_rgb(global const int* row_ptr, global const int* cols, global const float* vals,
                           global const float4* X, global float4* Y, const int n)
{
    const int i = get_global_id(0);
    if (i >= n) return;
    Y[i] = row_gather(row_ptr, cols, vals, X, i);
}

/* One Jacobi sweep: B_out = E + rho * (F B_in). change[i] = (max_c |B_out - B_in|, max_c |B_out|). */
kernel void jacobi_step_rgb(global const int* row_ptr, global const int* cols, global const float* vals,
                            global const float4* E, global const float4* rho,
                            global const float4* B_in, global float4* B_out, global float2* change, const int n)
{
    const int i = get_global_id(0);
    if (i >= n) return;
    const float4 b = E[i] + rho[i] * row_gather(row_ptr, cols, vals, B_in, i);
    const float4 d = fabs(b - B_in[i]);
    const float4 a = fabs(b);
    /* NaN must not be hidden by fmax: propagate it explicitly */
    float dm = max(max(d.x, d.y), d.z);
    float am = max(max(a.x, a.y), a.z);
    if (isnan(b.x) || isnan(b.y) || isnan(b.z)) { dm = NAN; am = NAN; }
    B_out[i] = b;
    change[i] = (float2)(dm, am);
}

/* STREAM triad a = b + s * c over float4 (the device's streaming bandwidth, for the benchmark). */
kernel void triad(global float4* a, global const float4* b, global const float4* c, const float s)
{
    const size_t i = get_global_id(0);
    a[i] = b[i] + s * c[i];
}
