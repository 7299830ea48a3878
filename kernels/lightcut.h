/* lightcut.h — an error-bounded cut through a binary tree over the gather's emitting polygons
 * (Walter et al. 2005, "Lightcuts", with radiosity elements as the lights; Paquette, Poulin and
 * Drettakis 1998 for the hierarchy of area sources). Included by gather.cl with RCL_LIGHTCUT.
 *
 * Tree (host: radiosity_cl/render/lightcut.py): heap layout, node k has children 2k and 2k+1, the
 * root is 1, leaves are nodes L..2L-1 (L a power of two; leaf slot s = node L + s). Per node:
 *   lo = (box min, Phi)   Phi = sum over its leaves of mean(|W|) * A (a "power"; 0: empty)
 *   hi = (box max, cos of the half-angle of the cone holding its leaves' normals)
 *   ax = (cone axis, 0)   for a leaf: its normal
 * Per leaf slot: 4 polygon corners (counter-clockwise seen from the front), wp = (W / mean(|W|),
 * area), key = the Philox id of its visibility rays (the element id for a whole element, so that a
 * cut down to the leaves casts the full gather's rays).
 *
 * What one node contributes to the irradiance at x is sum_j W_j F(x -> j) V(x, j); a cut's term for
 * node k is an estimate of it with the same expectation:
 * - a leaf: Lambert's polygon formula times the kernel-weighted visible fraction by S rays
 *   (visible_fraction, gather.cl), as the full gather computes it;
 * - a cluster: a representative leaf r drawn by power (descending from k, child c with probability
 *   Phi_c / Phi_parent, so P(r) = Phi_r / Phi_k), a uniform point y on it and one shadow ray:
 *   Phi_k * (W_r / mean|W_r|) * cos_x cos_y / (pi |y - x|^2) * V(x, y) (unbiased: the pdf of y is
 *   Phi_r / (Phi_k A_r)). That is the term the traversal refines by; a cut of one point sums, for a
 *   cluster, a representative drawn afresh and its full gather term (Lambert's formula, its own
 *   rays) times Phi_k / Phi_r: unbiased too, and against the full gather with the same rays its error
 *   is the clusters' sampling alone (lightcut_gather, gather.cl).
 * Every term and the node's true contribution lie in [0, bound] (lc_bound, mean channel), so
 * refining the node of largest bound until every bound is below eps * (the cut's total) keeps
 * each term's error below that (Walter et al.'s criterion). As there, a child that holds its
 * parent's representative keeps its sample (scaled by Phi_child / Phi_parent): half the rays.
 */

#ifndef LC_MAX_CUT
#define LC_MAX_CUT 512              /* cut entries held per traversal (the heap's size) */
#endif
#ifndef LC_MAX_GROUP
#define LC_MAX_GROUP 256            /* receiver points sharing one cut */
#endif
#ifndef LC_NEAR_FACTOR
#define LC_NEAR_FACTOR 2.0f         /* a shared cut's leaves get Lambert's formula within this * sqrt(A) */
#endif
#ifndef LC_POINT_TERMS
#define LC_POINT_TERMS 0            /* 1: every point of a shared cut sums its terms as a one-point cut */
#endif
#ifndef LC_POINTWISE
#define LC_POINTWISE 16             /* groups up to this size are bounded point by point */
#endif

/* LC_CHECK 1 (a test build: render/lightcut.py CHECK): every index into the tree, the leaf slots, the
 * launch's points, the cut heap and a group's sums is checked against its array's size; one out of
 * range sets its LC_ERR_* bit in lc_err[0] and is replaced by 0, so the kernel runs on and the host
 * reports what went wrong instead of reading or writing past a buffer. lc_np: points in the launch. */
#ifndef LC_CHECK
#define LC_CHECK 0
#endif
#define LC_ERR_NODE 1
#define LC_ERR_SLOT 2
#define LC_ERR_POINT 4
#define LC_ERR_HEAP 8
#define LC_ERR_GROUP 16
#define LC_ERR_LAUNCH 32
#if LC_CHECK
#define LC_CHECK_PARAMS , const int lc_np, __global int *lc_err
#define LC_CHECK_ARGS , lc_np, lc_err
inline int lc_ix(int i, int n, int bit, __global int *err)
{
    if (i >= 0 && i < n)
        return i;
    atomic_or(err, bit);
    return 0;
}
#define LC_IX(i, n, bit) lc_ix((i), (n), (bit), lc_err)
#else
#define LC_CHECK_PARAMS
#define LC_CHECK_ARGS
#define LC_IX(i, n, bit) (i)
#endif
#define LC_NODE_ARGS nodes_lo, nodes_hi, nodes_ax, L, leaf_poly, leaf_wp, leaf_key LC_CHECK_ARGS
#define LC_NODE_PARAMS const __global float4 *nodes_lo, const __global float4 *nodes_hi, \
    const __global float4 *nodes_ax, const int L, const __global float4 *leaf_poly, \
    const __global float4 *leaf_wp, const __global uint *leaf_key LC_CHECK_PARAMS
#define LC_N(k) LC_IX((k), 2 * L, LC_ERR_NODE)                 /* a node */
#define LC_S(r) LC_IX((r), L, LC_ERR_SLOT)                     /* a leaf slot */
#define LC_C(r, j) (4 * LC_S(r) + (j))                         /* corner j of leaf slot r */
#define LC_P(p) LC_IX((p), lc_np, LC_ERR_POINT)                /* a point of the launch */
#define LC_H(i) LC_IX((i), LC_MAX_CUT, LC_ERR_HEAP)            /* a cut heap entry */
#define LC_G(s) LC_IX((s), LC_MAX_GROUP, LC_ERR_GROUP)         /* a point of the group */

/* cos(max(0, alpha - theta - beta)) from cos alpha, cos theta and sin beta (beta <= pi/2): the
 * largest cosine between a direction within theta of an axis and one within beta of a direction at
 * angle alpha from it. May be <= 0 (no pair within 90 degrees). */
inline float lc_cos_bound(float ca, float ct, float sb)
{
    float cb = sqrt(fmax(1.0f - sb * sb, 0.0f));
    float st = sqrt(fmax(1.0f - ct * ct, 0.0f));
    if (!(ct + cb > 0.0f))                       /* theta + beta >= pi */
        return 1.0f;
    float cg = ct * cb - st * sb, sg = st * cb + ct * sb;
    if (ca >= cg)                                /* alpha <= theta + beta */
        return 1.0f;
    float sa = sqrt(fmax(1.0f - ca * ca, 0.0f));
    return fmin(ca * cg + sa * sg, 1.0f);
}

/* Upper bound, over every point y of node k's box and every normal in its cone, of
 * Phi_k cos_x cos_y / (pi |y - x|^2): bounds both the node's mean-channel contribution at
 * (x, n) and any estimate of it. 0 where the whole box is below x's horizon or every leaf faces
 * away from x; INFINITY where x is inside the box. */
inline float lc_bound(float3 x, float3 n, float4 lo, float4 hi, float4 ax)
{
    if (!(lo.w > 0.0f))
        return 0.0f;
    float3 c = 0.5f * (lo.xyz + hi.xyz), e = 0.5f * (hi.xyz - lo.xyz);
    float3 v = c - x;
    /* cos at the receiver: n.(y - x) <= n.(c - x) + |n|.e over the box, and |y - x| >= dmin */
    float nr = dot(n, v) + dot(fabs(n), e);
    if (!(nr > 0.0f))
        return 0.0f;
    float3 q = fmax(fabs(v) - e, (float3)(0.0f));
    float d2 = dot(q, q);
    if (!(d2 > 0.0f))
        return INFINITY;
    float cr = fmin(1.0f, nr / sqrt(d2));
    /* cos at the emitter: the directions from the box to x lie within beta of u = (x - c)/|x - c|
     * (sin beta = |e| / |x - c|, the box's bounding sphere), the normals within theta of the
     * axis, so the angle between a normal and a direction is at least alpha - theta - beta */
    float ce = 1.0f;
    float L2 = dot(v, v), r2 = dot(e, e);
    if (L2 > r2 && hi.w > -1.0f) {
        float L = sqrt(L2);
        ce = lc_cos_bound(-dot(ax.xyz, v) / L, hi.w, sqrt(r2) / L);
        if (!(ce > 0.0f))
            return 0.0f;
    }
    return lo.w * cr * ce * M_1_PI_F / d2;
}

/* The same bound over every receiver point in the box (glo, ghi) with a normal within the cone
 * (gax, cos gct), for groups too large to bound point by point: the directions between the two
 * boxes lie within beta of the centres' direction (sin beta = (r_g + r_k) / L, bounding spheres). */
inline float lc_bound_box(float3 glo, float3 ghi, float3 gax, float gct, float4 lo, float4 hi, float4 ax)
{
    if (!(lo.w > 0.0f))
        return 0.0f;
    float3 q = fmax(fmax(lo.xyz - ghi, glo - hi.xyz), (float3)(0.0f));
    float d2 = dot(q, q);
    if (!(d2 > 0.0f))
        return INFINITY;
    float3 v = 0.5f * (lo.xyz + hi.xyz) - 0.5f * (glo + ghi);
    float r = 0.5f * (length(hi.xyz - lo.xyz) + length(ghi - glo));
    float L = length(v);
    if (!(L > r))
        return lo.w * M_1_PI_F / d2;
    float sb = r / L;
    float cr = gct > -1.0f ? lc_cos_bound(dot(gax, v) / L, gct, sb) : 1.0f;
    float ce = hi.w > -1.0f ? lc_cos_bound(-dot(ax.xyz, v) / L, hi.w, sb) : 1.0f;
    if (!(cr > 0.0f) || !(ce > 0.0f))
        return 0.0f;
    return lo.w * cr * ce * M_1_PI_F / d2;
}

/* The leaf slot a cluster's representative lands on: descend from node k, child c with probability
 * Phi_c / (Phi_left + Phi_right), one 32-bit Philox word per level. */
inline int lc_sample_leaf(LC_NODE_PARAMS, int k, philox4x32_ctr_t ctr, philox4x32_key_t key)
{
    philox4x32_ctr_t r = philox4x32(ctr, key);
    int used = 0;
    while (k < L) {
        if (used == 4) {
            ctr.v[3] += 1u;
            r = philox4x32(ctr, key);
            used = 0;
        }
        float u = philox_unit(r.v[used++]);
        float pl = nodes_lo[LC_N(2 * k)].w, pr = nodes_lo[LC_N(2 * k + 1)].w;
        k = !(pr > 0.0f) ? 2 * k : !(pl > 0.0f) ? 2 * k + 1 : (u * (pl + pr) < pl ? 2 * k : 2 * k + 1);
    }
    return k - L;
}

/* A uniform point on polygon v0..v3 (two triangles (0,1,2), (0,2,3) picked by area). */
inline float3 lc_point_on(float3 v0, float3 v1, float3 v2, float3 v3, float u, float v)
{
    float a1 = length(cross(v1 - v0, v2 - v0));
    float a2 = length(cross(v2 - v0, v3 - v0));
    return polygon_point(v0, v1, v2, v3, a1 / (a1 + a2), u, v);
}

/* One cut entry. A cluster's representative point is re-drawn from (src, the group's first point)
 * with lc_rep_point, so it need not be stored. */
typedef struct {
    int node;
    int rep;        /* leaf slot of the representative (a leaf: its own slot) */
    int src;        /* node whose Philox draw gave the representative (a leaf: itself) */
    float bound;
    float gv;       /* the term at the group's first point / (Phi_k * W_r / mean|W_r|) */
    float vis;      /* its visibility there (a cluster: 0 or 1; a leaf: the visible fraction) */
    float g;        /* its unoccluded term there, gv = g * vis */
} LcEntry;

/* Heap of cut entries, largest bound on top. */
typedef struct {
    LcEntry e[LC_MAX_CUT];
    int size;
#if LC_CHECK
    __global int *lc_err;
#endif
} LcHeap;

inline void lc_sift_down(LcHeap *h, int i)
{
#if LC_CHECK
    __global int *lc_err = h->lc_err;
#endif
    LcEntry x = h->e[LC_H(i)];
    for (;;) {
        int c = 2 * i + 1;
        if (c >= h->size)
            break;
        if (c + 1 < h->size && h->e[LC_H(c + 1)].bound > h->e[LC_H(c)].bound)
            c += 1;
        if (!(h->e[LC_H(c)].bound > x.bound))
            break;
        h->e[LC_H(i)] = h->e[LC_H(c)];
        i = c;
    }
    h->e[LC_H(i)] = x;
}

inline void lc_push(LcHeap *h, LcEntry x)
{
#if LC_CHECK
    __global int *lc_err = h->lc_err;
#endif
    int i = h->size++;
    while (i > 0) {
        int p = (i - 1) / 2;
        if (!(x.bound > h->e[LC_H(p)].bound))
            break;
        h->e[LC_H(i)] = h->e[LC_H(p)];
        i = p;
    }
    h->e[LC_H(i)] = x;
}

/* depth of heap node k (root 1 at depth 0) */
inline int lc_depth(int k) { return 31 - clz(k); }

/* does node k hold leaf node l? */
inline bool lc_holds(int k, int l) { return (l >> (lc_depth(l) - lc_depth(k))) == k; }
