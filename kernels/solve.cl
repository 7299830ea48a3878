/* solve.cl — radiosity iteration over a sparse form-factor matrix, RGB.
 *
 * Why: one Jacobi sweep B' = E + rho * (F B) is a sparse gather, bound on PoCL/CPU by the X[c]
 * gathers and by instructions per entry, not by streaming F. F is stored for that
 * (sell.SellRows), following SELL-C-sigma (Kreutzer et al. 2014, "A unified sparse matrix data
 * format for efficient general sparse matrix-vector multiplication on modern processors"):
 *  - column blocks of BLOCK_COLUMNS elements, processed block after block over all rows (the
 *    chunks of block 0 first), so the block of X being gathered stays in L1 while F streams past;
 *  - in each block, chunks of 8 rows (sorted by length inside windows of rows, so a chunk's rows
 *    are about equally long), entries stored "column-major": entry k of the 8 rows lie together,
 *    padded to the chunk's longest row. One work-item sums one chunk with one float4 accumulator
 *    per row: loops with no row ends inside them, no stores, 8 independent chains (PoCL does not
 *    vectorise loops across work-items, so the ILP must be in the loop);
 *  - value classes: a Monte Carlo F has F_ij = c_ij / K_i, and c = 1 or 2 for ~95% of the entries
 *    (Cornell box, K = 1024). Each row's smallest and second smallest values (where at least two
 *    of its entries have them) are its two classes: their entries are stored as columns only, in a
 *    segment of their own, summed as plain X sums and scaled once per chunk row (2 instructions and
 *    2 bytes per entry instead of 3 and 6). The other entries (the valued segment) keep float32
 *    values. Each of a chunk's three segments is padded to its longest row there. (A class sum
 *    adds X unscaled, so it overflows float32 once the plain sum of its X passes ~3.4e38, up to
 *    K/c times earlier than the scaled sum would; the solver then reports non-finite radiosity.);
 *  - X is packed RGB, 12 bytes per element, 5 elements per 64-byte line (none straddles a line),
 *    read as an unaligned float4 whose 4th lane is ignored: 20% less cache than float4 per element.
 *    F's columns are stored as byte offsets from their column block's start in X (each block starts
 *    a line with an always-zero slot, what padding entries read): 16 bits wide while a block spans
 *    <= 64 KiB (up to 5119 columns; RCL_WIDE_COLUMNS selects 32 bits beyond), which cuts the bytes
 *    streamed per entry from 8 to 6 (2 in the class segments), and no index arithmetic in the loop;
 *  - each chunk writes its 8 block sums to a partial-sum array P[block][row] (packed RGB, 12 bytes:
 *    written, read for ownership and read again, the partials are ~12% of a sweep's traffic at 16
 *    blocks, and float4 ones measured ~5% slower); a second kernel adds
 *    a row's partials in block order. Every sum has a FIXED order (within a block: class 0 in
 *    column order, scaled; class 1 in column order, scaled, added; then the valued entries in
 *    column order; blocks ascending): the same F and X give bit-identical results.
 * The layout is tuned for CPUs (one work-item reads 8 consecutive entries); a GPU would want
 * SELL-C with C = the warp width and one row per lane (coalesced F reads).
 * Never build with -cl-fast-relaxed-math.
 */

/* one packed RGB element: 3 floats at a 12-byte stride, 5 per 64-byte line. Aligned to 4 (not 1):
 * one unaligned 16-byte load on CPUs, four 4-byte loads (not sixteen byte loads) where a compiler
 * must split it. */
typedef struct __attribute__((packed, aligned(4))) { float4 v; } unaligned_float4;
#define X_AT(X, offset) (((global const unaligned_float4*)((global const char*)(X) + (offset)))->v)
#ifdef RCL_WIDE_COLUMNS     /* column blocks spanning >= 64 KiB of X (sell.layout_defines) */
typedef uint column_offset;
#else
typedef ushort column_offset;
#endif
/* The packed X (sell.x_offsets): column block b (elements b*width..) takes block_bytes(width)
 * bytes from b * block_bytes, slot 0 always zero, element b*width + s in slot s + 1. width + 1 is a
 * multiple of 5, so every block starts a line. */
inline uint block_bytes(const uint width) { return (width + 1u) / 5u * 64u; }
inline uint slot_offset(const uint s) { return (s / 5u) * 64u + (s % 5u) * 12u; }
inline uint column_in_block(const uint c, const uint width) { return slot_offset(c % width + 1u); }
inline uint x_offset(const uint c, const uint width) { return (c / width) * block_bytes(width) + column_in_block(c, width); }
inline void x_store(global float* X, const uint c, const uint width, const float4 v)
{
    global float* p = (global float*)((global char*)X + x_offset(c, width));
    p[0] = v.x; p[1] = v.y; p[2] = v.z;
}

/* partial sum k (block * n + row) of P: packed RGB, 12 bytes each (sell.partial_floats: the spare
 * slot at its end keeps the last real partial's unaligned 16-byte read inside P) */
inline void partial_store(global float* P, const int k, const float4 a)
{
    global float* p = P + 3 * (size_t)k;
    p[0] = a.x; p[1] = a.y; p[2] = a.z;
}
inline float4 partial_load(global const float* P, const size_t k)
{
    return ((global const unaligned_float4*)(P + 3 * k))->v;
}

/* Block sums of one chunk (chunks first.. on this device: the chunks are split across the devices
 * of a multi-device context, each writing its own partials), in block w / chunks_per_block (cols
 * are byte offsets from that block's start in X). The chunk's entries are three segments, each
 * stored 8 per step (entry k of row r at segment start + 8k + r) and padded to the chunk's longest
 * row in it: chunk[w] = (class 0 start, class 1 start, valued start, end). A class segment holds
 * only columns: every entry of row r there has the value chunk_scale[w][class][r] (the row's
 * smallest, or second smallest, value: sell.row_classes), so its sum is a plain sum of X
 * scaled once. The valued segment's values start at vals[chunk_vals[w]], 8 per step.
 * chunk_rows[w][r] = where row r's sum goes in P (block * n + row, or the spare slot P[blocks * n]
 * for the rows that pad the last chunk of a block: written by several chunks, never read).
 * Order of the sum (fixed): class 0 in column order, times its scale; class 1 in column order,
 * times its scale, added; then the valued entries in column order. */
#define CHUNK_COLUMNS_STEP(c) const uint c0 = c[0], c1 = c[1], c2 = c[2], c3 = c[3], c4 = c[4], c5 = c[5], c6 = c[6], c7 = c[7]
#define CLASS_SUM(a, c, end) for (; c < end; c += 8) { CHUNK_COLUMNS_STEP(c); \
        a##0 += X_AT(Xb, c0); a##1 += X_AT(Xb, c1); a##2 += X_AT(Xb, c2); a##3 += X_AT(Xb, c3); \
        a##4 += X_AT(Xb, c4); a##5 += X_AT(Xb, c5); a##6 += X_AT(Xb, c6); a##7 += X_AT(Xb, c7); }
kernel void sell_gather(global const int4* chunk, global const int* chunk_vals, global const int* chunk_rows,
                        global const float* chunk_scale, global const column_offset* cols,
                        global const float* vals, global const float* X, global float* P, const int first,
                        const int chunks, const int chunks_per_block, const int width)
{
    if ((int)get_global_id(0) >= chunks) return;
    const int w = first + (int)get_global_id(0);      /* chunks [first, first + chunks): one device's share */
    const int4 se = chunk[w];
    global const float* const Xb = (global const float*)((global const char*)X + (size_t)(w / chunks_per_block) * block_bytes((uint)width));
    global const column_offset* c = cols + (size_t)se.x;
    global const column_offset* const class1 = cols + (size_t)se.y;
    global const column_offset* const valued = cols + (size_t)se.z;
    global const column_offset* const c_end = cols + (size_t)se.w;
    float4 a0 = (float4)(0.0f), a1 = a0, a2 = a0, a3 = a0, a4 = a0, a5 = a0, a6 = a0, a7 = a0;
    float4 b0 = a0, b1 = a0, b2 = a0, b3 = a0, b4 = a0, b5 = a0, b6 = a0, b7 = a0;
    CLASS_SUM(a, c, class1)
    CLASS_SUM(b, c, valued)
    global const float* s = chunk_scale + 16 * (size_t)w;    /* [class][row] */
    a0 = a0 * s[0] + b0 * s[8];  a1 = a1 * s[1] + b1 * s[9];  a2 = a2 * s[2] + b2 * s[10]; a3 = a3 * s[3] + b3 * s[11];
    a4 = a4 * s[4] + b4 * s[12]; a5 = a5 * s[5] + b5 * s[13]; a6 = a6 * s[6] + b6 * s[14]; a7 = a7 * s[7] + b7 * s[15];
    global const float* v = vals + (size_t)chunk_vals[w];
    for (; c < c_end; c += 8, v += 8) {
        CHUNK_COLUMNS_STEP(c);
        a0 += v[0] * X_AT(Xb, c0); a1 += v[1] * X_AT(Xb, c1); a2 += v[2] * X_AT(Xb, c2); a3 += v[3] * X_AT(Xb, c3);
        a4 += v[4] * X_AT(Xb, c4); a5 += v[5] * X_AT(Xb, c5); a6 += v[6] * X_AT(Xb, c6); a7 += v[7] * X_AT(Xb, c7);
    }
    global const int* rows = chunk_rows + 8 * (size_t)w;
    partial_store(P, rows[0], a0); partial_store(P, rows[1], a1); partial_store(P, rows[2], a2); partial_store(P, rows[3], a3);
    partial_store(P, rows[4], a4); partial_store(P, rows[5], a5); partial_store(P, rows[6], a6); partial_store(P, rows[7], a7);
}

/* row i's sum over its block partials, blocks ascending (the fixed order) */
inline float4 partial_sum(global const float* P, const int i, const int n, const int blocks)
{
    float4 g = partial_load(P, (size_t)i);
    for (int b = 1; b < blocks; ++b) g += partial_load(P, (size_t)b * n + i);
    return g;                       /* lane w (the next partials' first channels) is never used */
}

/* Y = F X (irradiance gathered from exitances X), from the partials of sell_gather. */
kernel void gather_finish(global const float* P, global float4* Y, const int n, const int blocks)
{
    const int i = get_global_id(0);
    if (i >= n) return;
    Y[i] = partial_sum(P, i, n, blocks);
}

/* The end of one Jacobi sweep: B_out = E + rho * (F B_in), also packed for the next sweep's
 * gathers (X_out); change[i] = (max_c |B_out - B_in|, max_c |B_out|). */
kernel void jacobi_finish(global const float* P, global const float4* E, global const float4* rho,
                          global const float4* B_in, global float4* B_out, global float* X_out,
                          global float2* change, const int n, const int blocks, const int width)
{
    const int i = get_global_id(0);
    if (i >= n) return;
    const float4 b = E[i] + rho[i] * partial_sum(P, i, n, blocks);
    const float4 d = fabs(b - B_in[i]);
    const float4 a = fabs(b);
    /* NaN must not be hidden by fmax: propagate it explicitly */
    float dm = max(max(d.x, d.y), d.z);
    float am = max(max(a.x, a.y), a.z);
    if (isnan(b.x) || isnan(b.y) || isnan(b.z)) { dm = NAN; am = NAN; }
    B_out[i] = b;
    x_store(X_out, (uint)i, (uint)width, b);
    change[i] = (float2)(dm, am);
}

/* X (float4 per element) packed for sell_gather. */
kernel void pack_x(global const float4* X, global float* X_packed, const int n, const int width)
{
    const int i = get_global_id(0);
    if (i < n) x_store(X_packed, (uint)i, (uint)width, X[i]);
}

/* Building the layout from CSR on the device (sell.DeviceMatrix). First, one work-item per row
 * (row_segments): the row's two value classes (sell.row_classes): its smallest value and its
 * second smallest, each kept only if at least two of the row's entries have it (else NaN, which no
 * entry equals; in a Monte Carlo F a row's entries are c/K, c rays of K hit that element, and c = 1
 * or 2 for ~95% of them); then, in a second pass over the row, how many of its entries fall in each
 * (column block, segment) (sell.segment_counts): the host plans the chunks from those counts
 * (sell.sell_plan). */
inline int entry_segment(const float v, const float2 q) { return v == q.x ? 0 : (v == q.y ? 1 : 2); }

kernel void row_segments(global const int* row_ptr, global const int* cols, global const float* vals,
                         global float2* classes, global int* count, const int n, const int blocks, const int width)
{
    const int i = get_global_id(0);
    if (i >= n) return;
    const int begin = row_ptr[i], end = row_ptr[i + 1];
    float q0 = INFINITY, q1 = INFINITY;
    int n0 = 0, n1 = 0;
    for (int k = begin; k < end; ++k) {
        const float v = vals[k] + 0.0f;              /* -0.0 -> +0.0 (the host reference does the same) */
        if (v < q0) { q1 = q0; n1 = n0; q0 = v; n0 = 1; }
        else if (v == q0) ++n0;
        else if (v < q1) { q1 = v; n1 = 1; }
        else if (v == q1) ++n1;
    }
    const float2 q = (float2)(n0 >= 2 ? q0 : NAN, n1 >= 2 ? q1 : NAN);
    classes[i] = q;
    global int* c = count + 3 * (size_t)i * blocks;  /* this row's counts: [block][segment] */
    for (int j = 0; j < 3 * blocks; ++j) c[j] = 0;
    for (int k = begin; k < end; ++k) ++c[3 * (cols[k] / width) + entry_segment(vals[k], q)];
}

/* One work-item per row, as row_segments: entry k of the row's segment s in block b (g = row * blocks
 * + b) goes to slot[3 g + s] + 8 k, a valued one's value to vslot[g] + 8 k (the padding was filled
 * before: value 0 at offset 0, the block's zero slot). Columns ascend, so blocks come in order. */
kernel void sell_fill(global const int* row_ptr, global const int* cols, global const float* vals,
                      global const float2* classes, global const int* slot, global const int* vslot,
                      global column_offset* out_cols, global float* out_vals, const int n, const int blocks,
                      const int width)
{
    const int i = get_global_id(0);
    if (i >= n) return;
    const float2 q = classes[i];
    int block = -1;
    size_t o[3] = {0, 0, 0}, ov = 0;
    for (int k = row_ptr[i]; k < row_ptr[i + 1]; ++k) {
        const uint c = (uint)cols[k];
        const int b = (int)(c / (uint)width);
        if (b != block) {
            block = b;
            const size_t g = (size_t)i * blocks + b;
            o[0] = (size_t)slot[3 * g]; o[1] = (size_t)slot[3 * g + 1]; o[2] = (size_t)slot[3 * g + 2];
            ov = (size_t)vslot[g];
        }
        const int s = entry_segment(vals[k], q);
        out_cols[o[s]] = (column_offset)column_in_block(c, (uint)width);
        o[s] += 8;
        if (s == 2) { out_vals[ov] = vals[k]; ov += 8; }
    }
}

/* Reading F alone, in CSR, one row per work-item, 8 entries per step, without the X[c] gathers:
 * what reading F's CSR once costs (the benchmark's peer of a sweep), not used by the solver.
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
