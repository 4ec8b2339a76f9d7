/* Mesh kernels (core/mesh.py): the triangles' area vectors summed into faces and vertices, and the
 * orientation check in linear time.
 *
 * pse_area_normals makes numpy's sums in numpy's order (bincount adds in index order), with the
 * same products (no fused multiply-adds), so its sums are bit-identical to the numpy path's.
 *
 * pse_orient_pairs, pse_orient_walk:
 * numpy pairs the half-edges by sorting all of them (about 6M for a 1M-vertex part) and walks the
 * faces with scipy's graph routines; this buckets the half-edges by their lower vertex (a counting
 * sort), pairs them inside each small bucket and walks the faces breadth first. For a mesh whose
 * components are orientable every count is the numpy path's (tested against it and against a plain
 * walk); for a non-orientable component, the number of flipped faces depends on the spanning tree
 * either way.
 *
 * No C library: every buffer comes from the caller (numpy arrays), sizes given below.
 */
#include <stdint.h>

#if defined(_WIN32)
#define EXPORT __declspec(dllexport)
#else
#define EXPORT __attribute__((visibility("default")))
#endif

/* Heapsort's sift-down of x[root] in the heap x[0..n). */
static void sift_down(int64_t *x, int64_t root, int64_t n)
{
    for (;;) {
        int64_t child = 2 * root + 1;
        if (child >= n) return;
        if (child + 1 < n && x[child] < x[child + 1]) child++;
        if (x[root] >= x[child]) return;
        const int64_t t = x[root]; x[root] = x[child]; x[child] = t;
        root = child;
    }
}

/* Sort x[0..n) ascending: insertion sort for the usual few, heapsort beyond. */
static void sort_entries(int64_t *x, int64_t n)
{
    if (n <= 24) {
        for (int64_t i = 1; i < n; i++) {
            const int64_t v = x[i];
            int64_t j = i - 1;
            while (j >= 0 && x[j] > v) { x[j + 1] = x[j]; j--; }
            x[j + 1] = v;
        }
        return;
    }
    for (int64_t start = n / 2 - 1; start >= 0; start--) sift_down(x, start, n);
    for (int64_t end = n - 1; end > 0; end--) {
        const int64_t t = x[0]; x[0] = x[end]; x[end] = t;
        sift_down(x, 0, end);
    }
}

/* Version of the calling convention below. */
EXPORT int64_t pse_orient_version(void) { return 5; }

/* Runs BODY for each edge in the sorted buckets, with count (its uses), h1 and h2 (its two
 * half-edges when count is 2, else h2 = -1) and same (both run the same way). */
#define FOR_EACH_PAIR(V, bucket, entries, BODY)                                                   \
    for (int64_t v = 0, begin = 0; v < (V); begin = (bucket)[v], v++) {                           \
        const int64_t end = (bucket)[v];                                                          \
        for (int64_t i = begin; i < end;) {                                                       \
            int64_t j = i + 1;                                                                    \
            while (j < end && ((entries)[j] >> 32) == ((entries)[i] >> 32)) j++;                  \
            const int64_t count = j - i;                                                          \
            const int32_t h1 = (int32_t)(((entries)[i] & 0xffffffff) >> 1);                       \
            const int32_t h2 = count == 2 ? (int32_t)(((entries)[i + 1] & 0xffffffff) >> 1) : -1;  \
            const int32_t same = count == 2 && ((entries)[i] & 1) == ((entries)[i + 1] & 1);      \
            BODY                                                                                  \
            i = j;                                                                                \
        }                                                                                         \
    }

/* The face of half-edge h: h / k for faces of one size k (3 and 4 divide by a constant), else
 * owner[h]. */
static inline int32_t face_of(int32_t h, int64_t k, const int32_t *owner)
{
    return k == 3 ? h / 3 : k == 4 ? h >> 2 : k > 0 ? (int32_t)(h / k) : owner[h];
}

/* Orientation counts, first part: pair the half-edges of F faces given as polygons (corners
 * flat[starts[f] .. starts[f + 1])) and count. Indices are int32 (half the memory to touch; the
 * caller checks H and V < 2^30). A mesh with no inconsistent edge is done here (nothing flipped,
 * orientable); otherwise pse_orient_walk goes on with the same buffers.
 *
 * flat (H)            vertex of each corner, 0 <= flat[h] < V (checked by the caller)
 * starts (F + 1)      offsets of the faces in flat, starts[F] = H
 * k                   the faces' one size, or 0 when they differ
 * owner (H), int32    out (k = 0 only, else unused and may be NULL): the face of each half-edge
 * entries (H), int64  out: per half-edge (upper end << 32) | (h << 1) | (starts at the lower end),
 *                     bucketed by the lower end and sorted, so that a bucket pairs without gathers
 * bucket (V + 1)      int32, zeroed by the caller (a clearing loop here would become a call to
 *                     the C library's memset); out: where each vertex's bucket ends
 * out (4), int64      inconsistent edges, boundary edges, non-manifold edges, pairs
 */
EXPORT void pse_orient_pairs(int64_t F, int64_t V, int64_t k, const int32_t *flat, const int32_t *starts,
                             int32_t *owner, int64_t *entries, int32_t *bucket, int64_t *out)
{
    /* Each half-edge h runs from flat[h] to the face's next corner; bucket it by its lower end. */
    for (int32_t f = 0; f < F; f++) {
        const int32_t s = starts[f], e = starts[f + 1];
        for (int32_t h = s; h < e; h++) {
            const int32_t a = flat[h], b = flat[h + 1 < e ? h + 1 : s];
            if (k == 0) owner[h] = f;
            bucket[(a < b ? a : b) + 1]++;
        }
    }
    for (int64_t v = 0; v < V; v++) bucket[v + 1] += bucket[v];
    for (int32_t f = 0; f < F; f++) {
        const int32_t s = starts[f], e = starts[f + 1];
        for (int32_t h = s; h < e; h++) {
            const int32_t a = flat[h], b = flat[h + 1 < e ? h + 1 : s];
            const int64_t upper = a < b ? b : a, forward = a <= b;  /* a == b: as numpy, both alike */
            entries[bucket[a < b ? a : b]++] = (upper << 32) | ((int64_t)h << 1) | forward;
        }
    }
    /* bucket[v] is now where bucket v ends */
    for (int64_t v = 0, begin = 0; v < V; begin = bucket[v], v++)
        sort_entries(entries + begin, bucket[v] - begin);
    int64_t inconsistent = 0, boundary = 0, non_manifold = 0, pairs = 0;
    FOR_EACH_PAIR(V, bucket, entries,
        if (count == 1) boundary++;
        else if (count > 2) non_manifold++;
        else if (face_of(h1, k, owner) != face_of(h2, k, owner)) { inconsistent += same; pairs++; }
    )
    out[0] = inconsistent; out[1] = boundary; out[2] = non_manifold; out[3] = pairs;
}

/* Orientation counts, second part (for a mesh with inconsistent edges): a breadth-first walk over
 * the faces in index order, parity(neighbour) = parity xor same, from pse_orient_pairs' buffers.
 *
 * adj (H), int32      filled with -1 by the caller; per half-edge paired with another face,
 *                     2 * that face + same
 * queue, parity (F)   int32; parity filled with -1 by the caller (unvisited; then 0 or 1)
 * out (3), int64      flipped faces, orientable (1 / 0), connected components
 */
EXPORT void pse_orient_walk(int64_t F, int64_t V, int64_t k, const int32_t *starts, const int32_t *owner,
                            const int64_t *entries, const int32_t *bucket, int32_t *adj, int32_t *queue,
                            int32_t *parity, int64_t *out)
{
    FOR_EACH_PAIR(V, bucket, entries,
        if (count == 2) {
            const int32_t f1 = face_of(h1, k, owner);
            const int32_t f2 = face_of(h2, k, owner);
            if (f1 != f2) {
                adj[h1] = 2 * f2 + same;         /* each half-edge holds its neighbour face */
                adj[h2] = 2 * f1 + same;
            }
        }
    )
    int64_t flipped = 0, components = 0, orientable = 1;
    for (int32_t root = 0; root < F; root++) {
        if (parity[root] >= 0) continue;
        components++;
        int64_t head = 0, tail = 0, odd = 0;
        parity[root] = 0;
        queue[tail++] = root;
        while (head < tail) {
            const int32_t u = queue[head++];
            odd += parity[u];
            for (int32_t h = starts[u]; h < starts[u + 1]; h++) {
                if (adj[h] < 0) continue;                /* not paired with another face */
                const int32_t nb = adj[h] >> 1, want = parity[u] ^ (adj[h] & 1);
                if (parity[nb] < 0) { parity[nb] = want; queue[tail++] = nb; }
                else if (parity[nb] != want) orientable = 0;
            }
        }
        flipped += odd < tail - odd ? odd : tail - odd;
    }
    out[0] = flipped; out[1] = orientable; out[2] = components;
}

/* Version of the calling convention below. */
EXPORT int64_t pse_area_version(void) { return 2; }

/* Area vectors of T triangles, half the cross product of their edges, summed into their faces and
 * their corners' vertices.
 *
 * tris (T x 3)        corner vertices (checked by the caller: 0 <= tris < V)
 * verts (V x 3)       coordinates, mm
 * owner (T)           the face of each triangle, or NULL when triangle t is face t
 * faces (F x 3)       zeroed; face area vectors, mm^2 (when owner is NULL, the triangles' own)
 * acc (V x 3)         zeroed; per vertex, the sum of its triangles' area vectors
 * used (V)            uint8, zeroed, or NULL; 1 where a triangle uses the vertex
 * F, small2           with degenerate not NULL: *degenerate = the faces whose squared area is at
 *                     most small2
 */
EXPORT void pse_area_normals(int64_t T, const int64_t *tris, const double *verts, const int64_t *owner,
                             double *faces, double *acc, uint8_t *used, int64_t F, double small2,
                             int64_t *degenerate)
{
    for (int64_t t = 0; t < T; t++) {
        const int64_t i0 = tris[3 * t], i1 = tris[3 * t + 1], i2 = tris[3 * t + 2];
        const double *p0 = verts + 3 * i0, *p1 = verts + 3 * i1, *p2 = verts + 3 * i2;
        const double u0 = p1[0] - p0[0], u1 = p1[1] - p0[1], u2 = p1[2] - p0[2];
        const double w0 = p2[0] - p0[0], w1 = p2[1] - p0[1], w2 = p2[2] - p0[2];
        const double c0 = (u1 * w2 - u2 * w1) * 0.5, c1 = (u2 * w0 - u0 * w2) * 0.5, c2 = (u0 * w1 - u1 * w0) * 0.5;
        double *f = faces + 3 * (owner ? owner[t] : t);
        f[0] += c0; f[1] += c1; f[2] += c2;
        double *a = acc + 3 * i0;
        a[0] += c0; a[1] += c1; a[2] += c2;
        a = acc + 3 * i1;
        a[0] += c0; a[1] += c1; a[2] += c2;
        a = acc + 3 * i2;
        a[0] += c0; a[1] += c1; a[2] += c2;
        if (used) used[i0] = used[i1] = used[i2] = 1;
    }
    if (degenerate) {
        int64_t n = 0;
        for (int64_t i = 0; i < F; i++) {
            const double *f = faces + 3 * i;
            n += (f[0] * f[0] + f[1] * f[1]) + f[2] * f[2] <= small2;
        }
        *degenerate = n;
    }
}

/* Unit rows of acc (V x 3): out = acc / |acc| where |acc| > 1e-12 max |acc| (else 0), ok = 1
 * there. |a| = sqrt((a0 a0 + a1 a1) + a2 a2), as core/mesh.py's numpy path computes it: the same bits.
 * out (V x 3) and ok (V, uint8) zeroed by the caller. */
EXPORT void pse_unit_normals(int64_t V, const double *acc, double *out, uint8_t *ok)
{
    double largest = 0.0;
    for (int64_t v = 0; v < V; v++) {
        const double *a = acc + 3 * v;
        const double n = __builtin_sqrt((a[0] * a[0] + a[1] * a[1]) + a[2] * a[2]);
        largest = n > largest ? n : largest;
    }
    const double floor = 1e-12 * (largest > 1e-300 ? largest : 1e-300);
    for (int64_t v = 0; v < V; v++) {
        const double *a = acc + 3 * v;
        const double n = __builtin_sqrt((a[0] * a[0] + a[1] * a[1]) + a[2] * a[2]);
        if (n > floor) {
            out[3 * v] = a[0] / n; out[3 * v + 1] = a[1] / n; out[3 * v + 2] = a[2] / n;
            ok[v] = 1;
        }
    }
}
