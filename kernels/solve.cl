/* solve.cl — radiosity iteration over a sparse form-factor matrix, RGB in float4.
 *
 * Why: one Jacobi sweep B' = E + rho * (F B) is a sparse gather. One work-item per row sums its row
 * in a FIXED order (no atomics, no reductions across work-items), so the same F and B give
 * bit-identical results on every run. On PoCL/CPU the sweep is bound by the X[c] gathers (X lives in
 * L2, so nearly every entry is an L1 miss), not by streaming F. So F is stored column-blocked
 * (solvers.BlockedRows): row i is cut into segments, one per block of BLOCK_COLUMNS columns, each
 * padded with zero values to a multiple of 8 entries, and stored (work-group, block, row): the
 * segments of the rows of one work-group on one block lie together, so F still streams
 * sequentially while the block of X stays in L1. PoCL does not vectorise loops across work-items,
 * so each row loop is written for the CPU core: 8 entries per step, float4 (RGB) per entry, the
 * columns read in pairs as one 64-bit load (one load instead of two), the value broadcast from
 * memory, 8 independent accumulators. Never build with -cl-fast-relaxed-math.
 *
 * Buffers: seg (n x blocks) int2 = [start, end) of row i's segment in block b; cols, vals (padded
 * entries) int / float; colours are float4 (w unused).
 */

/* the two columns of a 64-bit pair, in memory order, on either endianness */
#ifdef __ENDIAN_LITTLE__
#define PAIR_FIRST(p) ((uint)(p))
#define PAIR_SECOND(p) ((uint)((p) >> 32))
#else
#define PAIR_FIRST(p) ((uint)((p) >> 32))
#define PAIR_SECOND(p) ((uint)(p))
#endif

/* Row i's sum over its segments in F's column-blocked layout (see the header), in a fixed order:
 * segment by segment (column blocks ascending), each 8 entries per step into 8 float4 accumulators
 * (entry k of a step into accumulator k) summed as a tree. Segments are padded with zero values to
 * multiples of 8 entries (a padding entry repeats a column of its segment), so there is no tail loop.
 * The barrier after each block makes PoCL run all rows of the work-group on that block before the
 * next, so the block of X stays in L1 while the work-group's rows gather from it. Every work-item
 * must reach the barriers: rows past n redo row n-1 without writing. */
inline float4 blocked_row_gather(global const int2* seg, global const int* cols, global const float* vals,
                                 global const float4* X, const int i, const int blocks)
{
    float4 acc = (float4)(0.0f);
    for (int blk = 0; blk < blocks; ++blk) {
        const int2 se = seg[(size_t)i * blocks + blk];
        global const ulong* pairs = (global const ulong*)(cols + (size_t)se.x);   /* 32-byte aligned */
        global const ulong* const pairs_end = (global const ulong*)(cols + (size_t)se.y);
        global const float* v = vals + (size_t)se.x;
        float4 a0 = (float4)(0.0f), a1 = a0, a2 = a0, a3 = a0, a4 = a0, a5 = a0, a6 = a0, a7 = a0;
        for (; pairs < pairs_end; pairs += 4, v += 8) {
            const ulong p0 = pairs[0], p1 = pairs[1], p2 = pairs[2], p3 = pairs[3];
            a0 += v[0] * X[PAIR_FIRST(p0)];
            a1 += v[1] * X[PAIR_SECOND(p0)];
            a2 += v[2] * X[PAIR_FIRST(p1)];
            a3 += v[3] * X[PAIR_SECOND(p1)];
            a4 += v[4] * X[PAIR_FIRST(p2)];
            a5 += v[5] * X[PAIR_SECOND(p2)];
            a6 += v[6] * X[PAIR_FIRST(p3)];
            a7 += v[7] * X[PAIR_SECOND(p3)];
        }
        acc += ((a0 + a1) + (a2 + a3)) + ((a4 + a5) + (a6 + a7));
        barrier(CLK_GLOBAL_MEM_FENCE);
    }
    return acc;
}

/* Y = F X (irradiance gathered from exitances X). */
kernel void csr_gather_rgb(global const int2* seg, global const int* cols, global const float* vals,
                           global const float4* X, global float4* Y, const int n, const int blocks)
{
    if (n <= 0) return;
    const int i = min((int)get_global_id(0), n - 1);
    const float4 y = blocked_row_gather(seg, cols, vals, X, i, blocks);
    if (get_global_id(0) < n) Y[i] = y;
}

/* One Jacobi sweep: B_out = E + rho * (F B_in). change[i] = (max_c |B_out - B_in|, max_c |B_out|). */
kernel void jacobi_step_rgb(global const int2* seg, global const int* cols, global const float* vals,
                            global const float4* E, global const float4* rho,
                            global const float4* B_in, global float4* B_out, global float2* change, const int n,
                            const int blocks)
{
    if (n <= 0) return;
    const int i = min((int)get_global_id(0), n - 1);
    const float4 g = blocked_row_gather(seg, cols, vals, B_in, i, blocks);
    if (get_global_id(0) >= n) return;
    const float4 b = E[i] + rho[i] * g;
    const float4 d = fabs(b - B_in[i]);
    const float4 a = fabs(b);
    /* NaN must not be hidden by fmax: propagate it explicitly */
    float dm = max(max(d.x, d.y), d.z);
    float am = max(max(a.x, a.y), a.z);
    if (isnan(b.x) || isnan(b.y) || isnan(b.z)) { dm = NAN; am = NAN; }
    B_out[i] = b;
    change[i] = (float2)(dm, am);
}

/* Building the blocked layout from CSR on the device (solvers.BlockedRows.on_device): one work-item
 * per (row i, block b), b fastest. The segment is found by binary search in the row's ascending columns. */
inline int2 csr_segment(global const int* row_ptr, global const int* cols, const int i, const int b, const int width)
{
    const int begin = row_ptr[i], end = row_ptr[i + 1];
    int lo = begin, hi = end;                        /* first entry with column >= b * width */
    const int c0 = b * width;
    while (lo < hi) { const int m = lo + (hi - lo) / 2; if (cols[m] < c0) lo = m + 1; else hi = m; }
    int lo2 = lo, hi2 = end;                         /* first entry with column >= (b + 1) * width */
    const int c1 = c0 + width;
    while (lo2 < hi2) { const int m = lo2 + (hi2 - lo2) / 2; if (cols[m] < c1) lo2 = m + 1; else hi2 = m; }
    return (int2)(lo, lo2);
}

kernel void blocked_counts(global const int* row_ptr, global const int* cols, global int* count,
                           const int n, const int blocks, const int width)
{
    const size_t g = get_global_id(0);
    if (g >= (size_t)n * blocks) return;
    const int2 r = csr_segment(row_ptr, cols, (int)(g / blocks), (int)(g % blocks), width);
    count[g] = r.y - r.x;
}

kernel void blocked_fill(global const int* row_ptr, global const int* cols, global const float* vals,
                         global const int2* seg, global int* out_cols, global float* out_vals,
                         const int n, const int blocks, const int width)
{
    const size_t g = get_global_id(0);
    if (g >= (size_t)n * blocks) return;
    const int2 r = csr_segment(row_ptr, cols, (int)(g / blocks), (int)(g % blocks), width);
    const int2 se = seg[g];
    int o = se.x;
    for (int k = r.x; k < r.y; ++k, ++o) { out_cols[o] = cols[k]; out_vals[o] = vals[k]; }
    const int pad_col = r.y > r.x ? cols[r.x] : 0;   /* padding reads a column the segment reads */
    for (; o < se.y; ++o) { out_cols[o] = pad_col; out_vals[o] = 0.0f; }
}

/* Reading F alone, with the sweep's layout (one work-item per row, 8 entries per step) but no
 * gathers: the benchmark's ceiling for this layout (how fast the rows stream), not used by the solver.
 * Y[i] = (sum of the row's values, xor of its columns as float bits, 0, 0) so nothing is optimised away. */
kernel void csr_stream_only(global const int* row_ptr, global const int* cols, global const float* vals,
                            global float4* Y, const int n)
{
    const int i = get_global_id(0);
    if (i >= n) return;
    int k = row_ptr[i];
    const int end = row_ptr[i + 1];
    float8 s = (float8)(0.0f);
    int8 x = (int8)(0);
    for (; k + 8 <= end; k += 8) {
        s += vload8(0, vals + k);
        x ^= vload8(0, cols + k);
    }
    float t = ((s.s0 + s.s1) + (s.s2 + s.s3)) + ((s.s4 + s.s5) + (s.s6 + s.s7));
    int y = (x.s0 ^ x.s1 ^ x.s2 ^ x.s3) ^ (x.s4 ^ x.s5 ^ x.s6 ^ x.s7);
    for (; k < end; ++k) { t += vals[k]; y ^= cols[k]; }
    Y[i] = (float4)(t, as_float(y), 0.0f, 0.0f);
}

/* STREAM triad a = b + s * c over float4 (the device's streaming bandwidth, for the benchmark). */
kernel void triad(global float4* a, global const float4* b, global const float4* c, const float s)
{
    const size_t i = get_global_id(0);
    a[i] = b[i] + s * c[i];
}
