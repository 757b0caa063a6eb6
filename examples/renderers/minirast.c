/*
 * minirast — a small software rasterizer for renderconf's external-renderer protocol.
 *
 *     minirast job.json
 *
 * reads a job (renderconf/scene.py: scene_to_job), draws it as the reference pipeline
 * does (docs/reference.md) and writes job.output.path in job.output.file_format: "pfm"
 * ("PF", RGB float32, little-endian, rows bottom-up) or "exr" (OpenEXR, RGBA float32) for
 * float32 cases, "png" (8-bit RGBA, rows top-down) for unorm8 cases. A version-2 job also
 * gets the depth buffer where job.output.depth says: the Z channel of the EXR ("exr-z"),
 * or a one-channel PFM ("Pf", float32, little-endian, rows bottom-up). A job it cannot
 * draw gets one line "not-supported: REASON" on stderr and exit status 77.
 *
 * The pipeline, in the course's order:
 *   1. vertex transform   clip = P·V·M·x; world = M·x; normal = (M⁻¹)ᵀ·n
 *   2. culling, clipping  frustum culling; Sutherland–Hodgman against −w ≤ x,y,z ≤ w
 *   3. rasterization      fixed point (8 subpixel bits), pixel centres, edge functions,
 *                         the tie rule "left and bottom edges in" (y up)
 *   4. shading            unlit or the course's Phong, per vertex or per fragment
 *   5. visibility         depth test, additive (one/zero) blending
 *   6. colour             linear / sRGB / gamma encoding, 8-bit quantisation
 *
 * Compile-time switches make deliberately wrong renderers from this one source (the suite
 * must catch each of them):
 *   -DNO_PERSPECTIVE  "smooth" attributes interpolated screen-linearly (affine)
 *   -DNO_GAMMA        linear values stored whatever encoding the case asks for
 *   -DNO_CLIP         no clipping: a primitive with a vertex at w ≤ 0 is dropped whole
 *   -DALL_TIES_IN     every pixel centre exactly on an edge is drawn (no tie rule)
 *   -DPIXEL_CORNERS   each pixel sampled at its corner (i, j), not its centre (i + ½, j + ½)
 *   -DROWS_BOTTOM_UP  the image written in window order, bottom row first (never turned)
 *   -DBLINN_FOR_PHONG Blinn's (nᵀh)₊^s computed where the course's Phong (rᵀv)₊^s is asked
 */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cjson/cJSON.h>
#include <png.h>

#define SUBPIXEL_BITS 8
#define UNIT (1 << (SUBPIXEL_BITS + 1)) /* fixed-point units per pixel (one extra bit) */
#define W_EPSILON 1e-12
#define MAX_LIGHTS 8
#define MAX_POLY 16

/* A vertex: clip position (0..3), colour (4..7), world position (8..10), normal (11..13).
 * The clipper interpolates all 14 columns alike. */
enum { CLIP = 0, COLOR = 4, WORLD = 8, NORMAL = 11, NV = 14 };
typedef struct { double v[NV]; } Vert;

typedef struct {
    int type; /* 0 directional, 1 point, 2 spot (GL) */
    double dir[3], pos[3], amb[3], dif[3], spec[3], att[3], cutoff_deg, exponent;
} Light;

typedef struct {
    /* output */
    int W, H, unorm8, encoding; /* 0 linear, 1 srgb, 2 gamma */
    double gamma, *color, *depth; /* buffers, row 0 at the bottom */
    /* shading */
    int phong, per_vertex, interp, hdr; /* interp 0 smooth, 1 noperspective, 2 flat;
                                            hdr 0 clamp, 1 max-normalize, 2 none */
    int local_viewer, nlights;
    double scene_ambient[3], eye[3], viewer_dir[3], hdr_max;
    Light lights[MAX_LIGHTS];
} Ctx;

typedef struct {
    double A[4], D[4], S[4], shininess;
} Material;

typedef struct {
    int cull_back, cull_front, ccw, depth_test, depth_write, depth_func, blend;
    int blend_src[2], blend_dst[2]; /* 1 = one, 0 = zero; [0] colour, [1] alpha */
    double vp[4], depth_range[2], point_size;
    Material mat;
    int primitive; /* 3 triangles, 2 lines, 1 points */
} DrawState;

static void not_supported(const char *reason) {
    fprintf(stderr, "not-supported: %s\n", reason);
    exit(77);
}

static void fail(const char *what) {
    fprintf(stderr, "minirast: %s\n", what);
    exit(1);
}

/* ---------- JSON helpers ------------------------------------------------------------ */

static cJSON *get(const cJSON *o, const char *key) {
    cJSON *v = cJSON_GetObjectItemCaseSensitive(o, key);
    if (!v) { fprintf(stderr, "minirast: job: missing key '%s'\n", key); exit(1); }
    return v;
}
static double num(const cJSON *o, const char *key) { return get(o, key)->valuedouble; }
static int is(const cJSON *o, const char *key, const char *s) {
    const cJSON *v = get(o, key);
    return cJSON_IsString(v) && strcmp(v->valuestring, s) == 0;
}
/* Up to n numbers of a JSON array into out; returns how many there were. */
static int nums(const cJSON *a, double *out, int n) {
    int i = 0;
    const cJSON *e;
    cJSON_ArrayForEach(e, a) { if (i < n) out[i] = e->valuedouble; i++; }
    return i;
}
static void mat4(const cJSON *a, double m[16]) { /* row-major 4×4 */
    int r = 0;
    const cJSON *row;
    cJSON_ArrayForEach(row, a) { if (r < 4) nums(row, m + 4 * r, 4); r++; }
}

/* ---------- 1. vertex transform ------------------------------------------------------- */

/* c = a·b for row-major 4×4 matrices. */
static void mul4(const double a[16], const double b[16], double c[16]) {
    for (int i = 0; i < 4; i++)
        for (int j = 0; j < 4; j++) {
            c[4 * i + j] = 0;
            for (int k = 0; k < 4; k++) c[4 * i + j] += a[4 * i + k] * b[4 * k + j];
        }
}

/* The normal matrix N = (M₃ₓ₃⁻¹)ᵀ (normals are covectors): the cofactor matrix of M₃ₓ₃
 * divided by its determinant. */
static void normal_matrix(const double m[16], double n[9]) {
#define M(i, j) m[4 * (i) + (j)]
    double c[9] = {
        M(1, 1) * M(2, 2) - M(1, 2) * M(2, 1), M(1, 2) * M(2, 0) - M(1, 0) * M(2, 2),
        M(1, 0) * M(2, 1) - M(1, 1) * M(2, 0), M(0, 2) * M(2, 1) - M(0, 1) * M(2, 2),
        M(0, 0) * M(2, 2) - M(0, 2) * M(2, 0), M(0, 1) * M(2, 0) - M(0, 0) * M(2, 1),
        M(0, 1) * M(1, 2) - M(0, 2) * M(1, 1), M(0, 2) * M(1, 0) - M(0, 0) * M(1, 2),
        M(0, 0) * M(1, 1) - M(0, 1) * M(1, 0)};
    double det = M(0, 0) * c[0] + M(0, 1) * c[1] + M(0, 2) * c[2];
#undef M
    for (int i = 0; i < 9; i++) n[i] = c[i] / det;
}

/* ---------- 4. shading ------------------------------------------------------------------ */

static double dot3(const double *a, const double *b) {
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}
static double clamp01(double v) { return fmin(fmax(v, 0.0), 1.0); }
static void normalize3(double *v) { /* a zero vector stays zero */
    double l = sqrt(dot3(v, v));
    if (l > 0) for (int i = 0; i < 3; i++) v[i] /= l;
}

/* The course's Phong model at world point p with normal n (world space):
 *   a_cs·A + Σ_l [ I_A·A + att·spot·( I_D·D·(lᵀn)₊ + I_S·S·(rᵀv)₊^s ) ],
 * r = 2(nᵀl)n − l; l = −normalize(direction) (directional) or normalize(position − p);
 * att = 1/(k_c + k_l·d + k_q·d²) for point and spot lights; spot (GL) = (c)₊^exponent
 * inside the cut-off, else 0, c = (−l)ᵀ·normalize(direction); v = the viewer direction
 * (infinite viewer) or normalize(eye − p). 0⁰ = 1. Alpha is the diffuse alpha. */
static void phong(const Ctx *cx, const Material *m, const double *p, const double *nrm,
                  double out[4]) {
    double n[3] = {nrm[0], nrm[1], nrm[2]}, v[3];
    normalize3(n);
    for (int i = 0; i < 3; i++) v[i] = cx->local_viewer ? cx->eye[i] - p[i] : cx->viewer_dir[i];
    normalize3(v);
    for (int i = 0; i < 3; i++) out[i] = cx->scene_ambient[i] * m->A[i];
    for (int k = 0; k < cx->nlights; k++) {
        const Light *L = &cx->lights[k];
        double l[3], d = 0, factor = 1;
        for (int i = 0; i < 3; i++) l[i] = L->type == 0 ? -L->dir[i] : L->pos[i] - p[i];
        if (L->type != 0) d = sqrt(dot3(l, l));
        normalize3(l);
        if (L->type != 0) factor = 1.0 / (L->att[0] + L->att[1] * d + L->att[2] * d * d);
        if (L->type == 2) {
            double axis[3] = {L->dir[0], L->dir[1], L->dir[2]}, ml[3] = {-l[0], -l[1], -l[2]};
            normalize3(axis);
            double c = dot3(ml, axis);
            factor *= c >= cos(L->cutoff_deg * M_PI / 180.0) ? pow(fmax(c, 0.0), L->exponent) : 0.0;
        }
        double nl = dot3(n, l);
#ifdef BLINN_FOR_PHONG
        double h[3] = {l[0] + v[0], l[1] + v[1], l[2] + v[2]}; /* h = normalize(l + v) */
        normalize3(h);
        double spec = pow(fmax(dot3(n, h), 0.0), m->shininess);
#else
        double r[3];
        for (int i = 0; i < 3; i++) r[i] = 2.0 * nl * n[i] - l[i];
        double spec = pow(fmax(dot3(r, v), 0.0), m->shininess);
#endif
        for (int i = 0; i < 3; i++)
            out[i] += L->amb[i] * m->A[i] +
                      factor * (L->dif[i] * m->D[i] * fmax(nl, 0.0) + L->spec[i] * m->S[i] * spec);
    }
    out[3] = m->D[3];
}

/* HDR handling: "clamp" every channel to [0, 1]; "max-normalize" divides RGB by the
 * largest value the scene can reach (hdr_max), then clamps; "none" keeps the value. */
static void apply_hdr(const Ctx *cx, double c[4]) {
    if (cx->hdr == 2) return;
    if (cx->hdr == 1 && cx->hdr_max > 0) for (int i = 0; i < 3; i++) c[i] /= cx->hdr_max;
    for (int i = 0; i < 4; i++) c[i] = clamp01(c[i]);
}

/* The fragment colour (linear RGBA) from the interpolated vertex values. Per-vertex (Gouraud)
 * colours were lit and corrected at the vertices; lines and points are lit per fragment. */
static void shade_fragment(const Ctx *cx, const DrawState *ds, const double *a, double out[4]) {
    memcpy(out, a + COLOR, 4 * sizeof(double));
    if (cx->phong && cx->per_vertex && ds->primitive == 3) return;
    if (cx->phong) phong(cx, &ds->mat, a + WORLD, a + NORMAL, out);
    apply_hdr(cx, out);
}

/* ---------- 6. colour ------------------------------------------------------------------- */

/* Linear → sRGB (IEC 61966-2-1): 12.92·v below 0.0031308, else 1.055·v^(1/2.4) − 0.055;
 * gamma: v^(1/γ). Both odd functions (negative values mirrored). */
static double encode1(const Ctx *cx, double v) {
#ifdef NO_GAMMA
    (void)cx;
    return v;
#else
    double a = fabs(v), s = v < 0 ? -1.0 : 1.0;
    if (cx->encoding == 1)
        return s * (a <= 0.0031308 ? 12.92 * a : 1.055 * pow(a, 1 / 2.4) - 0.055);
    if (cx->encoding == 2) return s * pow(a, 1.0 / cx->gamma);
    return v;
#endif
}

/* The inverse: sRGB → linear, V/12.92 below 0.04045, else ((V + 0.055)/1.055)^2.4; V^γ. */
static double decode1(const Ctx *cx, double v) {
#ifdef NO_GAMMA
    (void)cx;
    return v;
#else
    double a = fabs(v), s = v < 0 ? -1.0 : 1.0;
    if (cx->encoding == 1) return s * (a <= 0.04045 ? a / 12.92 : pow((a + 0.055) / 1.055, 2.4));
    if (cx->encoding == 2) return s * pow(a, cx->gamma);
    return v;
#endif
}

/* What the colour buffer keeps of an encoded value: float32 as is; unorm8 the 8-bit
 * code floor(255·clamp(v, 0, 1) + ½), as k/255. */
static double store1(const Ctx *cx, double v) {
    if (!cx->unorm8) return v;
    return floor(255.0 * clamp01(v) + 0.5) / 255.0;
}

/* ---------- 5. visibility ----------------------------------------------------------------- */

/* a FUNC b for GL's eight comparison functions (never, less, equal, lequal, greater,
 * notequal, gequal, always, numbered as GL does). */
static int compare(int func, double a, double b) {
    switch (func) {
    case 0: return 0;
    case 1: return a < b;
    case 2: return a == b;
    case 3: return a <= b;
    case 4: return a > b;
    case 5: return a != b;
    case 6: return a >= b;
    default: return 1;
    }
}

/* One fragment into pixel (x, y): z converted to the depth buffer's format (32-bit float),
 * the depth test z FUNC z_buffer (and the write), then blending src·F_src + dst·F_dst with
 * F ∈ {0, 1} in linear light (the destination decoded first, as an sRGB framebuffer does;
 * unorm8 clamps the source first), then encode and store. */
static void write_fragment(Ctx *cx, const DrawState *ds, int x, int y, double z, double src[4]) {
    size_t p = (size_t)y * cx->W + x;
    z = (double)(float)z; /* the test compares stored values (GL 4.6 §17.3.4) */
    if (ds->depth_test) {
        if (!compare(ds->depth_func, z, cx->depth[p])) return;
        if (ds->depth_write) cx->depth[p] = z;
    }
    double c[4];
    for (int i = 0; i < 4; i++) {
        c[i] = src[i];
        if (ds->blend) {
            int a = i == 3;
            double dst = a ? cx->color[4 * p + i] : decode1(cx, cx->color[4 * p + i]);
            if (cx->unorm8) c[i] = clamp01(c[i]);
            c[i] = c[i] * ds->blend_src[a] + dst * ds->blend_dst[a];
            if (cx->unorm8) c[i] = clamp01(c[i]);
        }
        cx->color[4 * p + i] = store1(cx, i == 3 ? c[i] : encode1(cx, c[i]));
    }
}

/* ---------- 3. rasterization -------------------------------------------------------------- */

/* Snap a window coordinate to the 2^-8 grid, to nearest (ties to even), in units of
 * 2^-9 pixel: X = 2·rint(x·2^8). Pixel centre i + ½ is then (2i + 1)·2^8. SAMPLE is
 * where in its pixel a pixel is sampled, in pixels: its centre, ½. */
static int64_t snap(double x) { return 2 * (int64_t)rint(x * (1 << SUBPIXEL_BITS)); }
#ifdef PIXEL_CORNERS
#define SAMPLE 0.0
static int64_t centre(int i) { return (int64_t)(2 * i) << SUBPIXEL_BITS; } /* the corner */
#else
#define SAMPLE 0.5
static int64_t centre(int i) { return (int64_t)(2 * i + 1) << SUBPIXEL_BITS; }
#endif

/* The edge function of a → b at p: E = (b_x − a_x)(p_y − a_y) − (b_y − a_y)(p_x − a_x),
 * twice the signed area of (a, b, p); > 0 when p lies to the left of a → b. */
static int64_t edge(const int64_t *a, const int64_t *b, int64_t px, int64_t py) {
    return (b[0] - a[0]) * (py - a[1]) - (b[1] - a[1]) * (px - a[0]);
}

/* Attributes at a fragment from screen-space weights λ of the primitive's k vertices:
 * smooth (perspective-correct) f = Σ λᵢfᵢ/wᵢ / Σ λᵢ/wᵢ; noperspective f = Σ λᵢfᵢ;
 * flat: the colour of the provoking vertex (the last of the original primitive). */
static void interpolate(const Ctx *cx, const Vert *v, int k, const double *lambda,
                        const Vert *provoking, double out[NV]) {
    double q[3], sum = 0;
    for (int i = 0; i < k; i++) {
#ifdef NO_PERSPECTIVE
        q[i] = lambda[i];
#else
        q[i] = cx->interp == 1 ? lambda[i] : lambda[i] / v[i].v[3];
#endif
        sum += q[i];
    }
    for (int a = 0; a < NV; a++) {
        out[a] = 0;
        for (int i = 0; i < k; i++) out[a] += q[i] / sum * v[i].v[a];
    }
    if (cx->interp == 2) memcpy(out + COLOR, provoking->v + COLOR, 4 * sizeof(double));
}

/* Depth is screen-linear, z = Σ λᵢ·z_win,i, clamped to the depth range. */
static double frag_depth(const DrawState *ds, const double *win_z, int k, const double *lambda) {
    double z = 0, lo = fmin(ds->depth_range[0], ds->depth_range[1]);
    double hi = fmax(ds->depth_range[0], ds->depth_range[1]);
    for (int i = 0; i < k; i++) z += lambda[i] * win_z[i];
    return fmin(fmax(z, lo), hi);
}

/* Window coordinates (OpenGL 4.6 §13.8.1): x_w = (x/w + 1)·W/2 + X0,
 * y_w = (y/w + 1)·H/2 + Y0, z_w = z/w·(f − n)/2 + (f + n)/2. */
static void to_window(const DrawState *ds, const Vert *v, double win[3]) {
    double w = v->v[3], n = ds->depth_range[0], f = ds->depth_range[1];
    win[0] = (v->v[0] / w + 1.0) * (ds->vp[2] / 2.0) + ds->vp[0];
    win[1] = (v->v[1] / w + 1.0) * (ds->vp[3] / 2.0) + ds->vp[1];
    win[2] = v->v[2] / w * ((f - n) / 2.0) + (f + n) / 2.0;
}

/* A triangle by edge functions on the fixed-point grid. Edge e runs from vertex e+1 to
 * e+2, opposite vertex e; a centre is inside when o·Eₑ > 0 for all three (o the
 * orientation). A centre exactly on an edge (Eₑ = 0) is inside when the edge's inward
 * normal n = o·(−d_y, d_x) points right (n_x > 0: a left edge) or, for a horizontal edge,
 * up (n_y > 0: a bottom edge). λₑ = Eₑ / E₀₁(v2). Back faces are culled on the snapped
 * area; zero-area triangles draw nothing. */
static void triangle(Ctx *cx, const DrawState *ds, const Vert v[3], const Vert *provoking) {
    int64_t f[3][2];
    double win[3][3], wz[3];
    for (int i = 0; i < 3; i++) {
        to_window(ds, &v[i], win[i]);
        f[i][0] = snap(win[i][0]);
        f[i][1] = snap(win[i][1]);
        wz[i] = win[i][2];
    }
    int64_t area2 = edge(f[0], f[1], f[2][0], f[2][1]);
    if (area2 == 0) return;
    int front = ds->ccw ? area2 > 0 : area2 < 0;
    if ((front && ds->cull_front) || (!front && ds->cull_back)) return;
    int64_t o = area2 > 0 ? 1 : -1, bias[3];
    for (int e = 0; e < 3; e++) {
        const int64_t *a = f[(e + 1) % 3], *b = f[(e + 2) % 3];
        int64_t nx = -(b[1] - a[1]) * o, ny = (b[0] - a[0]) * o;
        bias[e] = (nx > 0 || (nx == 0 && ny > 0)) ? 0 : 1;
#ifdef ALL_TIES_IN
        bias[e] = 0;
#endif
    }
    int64_t lo[2], hi[2];
    for (int c = 0; c < 2; c++) {
        lo[c] = f[0][c] < f[1][c] ? f[0][c] : f[1][c];
        lo[c] = f[2][c] < lo[c] ? f[2][c] : lo[c];
        hi[c] = f[0][c] > f[1][c] ? f[0][c] : f[1][c];
        hi[c] = f[2][c] > hi[c] ? f[2][c] : hi[c];
    }
    /* centres (2i+1)·2^8 = centre(i) inside [lo, hi]: i from ⌈(lo − centre(0))/2^9⌉ to
     * ⌊(hi − centre(0))/2^9⌋ */
    int64_t half = centre(0), i0, i1, j0, j1;
    i0 = (int64_t)ceil((double)(lo[0] - half) / UNIT);
    i1 = (int64_t)floor((double)(hi[0] - half) / UNIT);
    j0 = (int64_t)ceil((double)(lo[1] - half) / UNIT);
    j1 = (int64_t)floor((double)(hi[1] - half) / UNIT);
    if (i0 < 0) i0 = 0;
    if (j0 < 0) j0 = 0;
    if (i1 > cx->W - 1) i1 = cx->W - 1;
    if (j1 > cx->H - 1) j1 = cx->H - 1;
    for (int64_t j = j0; j <= j1; j++)
        for (int64_t i = i0; i <= i1; i++) {
            int64_t px = centre((int)i), py = centre((int)j), E[3];
            int in = 1;
            for (int e = 0; e < 3; e++) {
                E[e] = edge(f[(e + 1) % 3], f[(e + 2) % 3], px, py);
                in &= o * E[e] - bias[e] >= 0;
            }
            if (!in) continue;
            double lambda[3], attrs[NV], rgba[4];
            for (int e = 0; e < 3; e++) lambda[e] = (double)E[e] / (double)area2;
            interpolate(cx, v, 3, lambda, provoking, attrs);
            shade_fragment(cx, ds, attrs, rgba);
            write_fragment(cx, ds, (int)i, (int)j, frag_depth(ds, wz, 3, lambda), rgba);
        }
}

/* A line by the diamond-exit rule (OpenGL 4.6 §14.5.1): pixel f gets a fragment when the
 * segment a → b, both ends moved by −(ε, ε²) whichever way it travels, meets the diamond
 * |x − x_f| + |y − y_f| < ½ and its moved end b does not lie inside it. The fragment's
 * parameter is the projection of the centre, t = (p − a)·(b − a)/|b − a|². */
static void line(Ctx *cx, const DrawState *ds, const Vert v[2], const Vert *provoking) {
    double win[2][3], a[2], b[2], wz[2] = {0, 0};
    for (int i = 0; i < 2; i++) to_window(ds, &v[i], win[i]), wz[i] = win[i][2];
    for (int c = 0; c < 2; c++) { /* snapped, in pixels */
        a[c] = snap(win[0][c]) / (double)UNIT;
        b[c] = snap(win[1][c]) / (double)UNIT;
    }
    double dx = b[0] - a[0], dy = b[1] - a[1];
    if (dx == 0 && dy == 0) return;
    const double eps = 0x1p-20, eps2 = 0x1p-40; /* ε and ε²: below any snapped step */
    a[0] -= eps, a[1] -= eps2;
    b[0] -= eps, b[1] -= eps2;
    int i0 = (int)fmax(floor(fmin(a[0], b[0]) - 2), 0);
    int i1 = (int)fmin(ceil(fmax(a[0], b[0]) + 2), cx->W - 1);
    int j0 = (int)fmax(floor(fmin(a[1], b[1]) - 2), 0);
    int j1 = (int)fmin(ceil(fmax(a[1], b[1]) + 2), cx->H - 1);
    for (int j = j0; j <= j1; j++)
        for (int i = i0; i <= i1; i++) {
            double px = i + SAMPLE, py = j + SAMPLE, dist = INFINITY;
            /* the L1 distance to the segment is convex and piecewise linear in t: its
             * minimum is at t = 0, t = 1, or where one of its two terms vanishes */
            double ts[4] = {0, 1, dx != 0 ? (px - a[0]) / dx : 0, dy != 0 ? (py - a[1]) / dy : 0};
            for (int k = 0; k < 4; k++) {
                double t = fmin(fmax(ts[k], 0), 1);
                dist = fmin(dist, fabs(a[0] + t * dx - px) + fabs(a[1] + t * dy - py));
            }
            if (!(dist < 0.5) || fabs(b[0] - px) + fabs(b[1] - py) < 0.5) continue;
            double t = clamp01(((px - a[0]) * dx + (py - a[1]) * dy) / (dx * dx + dy * dy));
            double lambda[2] = {1 - t, t}, attrs[NV], rgba[4];
            interpolate(cx, v, 2, lambda, provoking, attrs);
            shade_fragment(cx, ds, attrs, rgba);
            write_fragment(cx, ds, i, j, frag_depth(ds, wz, 2, lambda), rgba);
        }
}

/* A point (OpenGL 4.6 §14.4): every pixel whose centre lies in the size × size square
 * around the snapped point, the left and bottom sides in, the right and top sides out. */
static void point(Ctx *cx, const DrawState *ds, const Vert *v) {
    double win[3], one = 1.0;
    to_window(ds, v, win);
    double half = ds->point_size * UNIT / 2.0, X = (double)snap(win[0]), Y = (double)snap(win[1]);
    for (int j = 0; j < cx->H; j++) {
        double c = (double)centre(j);
        if (!(c - (Y - half) >= 0 && (Y + half) - c > 0)) continue;
        for (int i = 0; i < cx->W; i++) {
            double d = (double)centre(i);
            if (!(d - (X - half) >= 0 && (X + half) - d > 0)) continue;
            double attrs[NV], rgba[4];
            interpolate(cx, v, 1, &one, v, attrs);
            shade_fragment(cx, ds, attrs, rgba);
            write_fragment(cx, ds, i, j, frag_depth(ds, &win[2], 1, &one), rgba);
        }
    }
}

/* ---------- 2. culling and clipping --------------------------------------------------- */

/* The seven planes d(x) ≥ 0 of the view volume: w ≥ ε (safe division), then
 * w ± x, w ± y, w ± z ≥ 0 (left, right, bottom, top, near, far). */
static double plane(int k, const Vert *v) {
    const double *c = v->v;
    switch (k) {
    case 0: return c[3] - W_EPSILON;
    case 1: return c[3] + c[0];
    case 2: return c[3] - c[0];
    case 3: return c[3] + c[1];
    case 4: return c[3] - c[1];
    case 5: return c[3] + c[2];
    default: return c[3] - c[2];
    }
}

/* a + t·(b − a) for every column: attributes are interpolated linearly in clip space. */
static Vert lerp(const Vert *a, const Vert *b, double t) {
    Vert r;
    for (int i = 0; i < NV; i++) r.v[i] = a->v[i] + t * (b->v[i] - a->v[i]);
    return r;
}

/* Normalized frustum culling: a primitive all of whose k vertices lie outside one and the
 * same plane of −w ≤ x, y, z ≤ w cannot be visible. */
static int culled(const Vert *v, int k) {
    for (int p = 1; p < 7; p++) {
        int out = 1;
        for (int i = 0; i < k; i++) out &= plane(p, &v[i]) < 0;
        if (out) return 1;
    }
    return 0;
}

/* Undo the noperspective f·w of draw() at the clipper's output: f = (f·w)/w. */
static void unweight(const Ctx *cx, Vert *v, int k) {
    if (cx->interp != 1) return;
    for (int i = 0; i < k; i++)
        for (int a = COLOR; a < NV; a++) v[i].v[a] /= v[i].v[3];
}

/* Sutherland–Hodgman: the polygon cut by each plane in turn; edge i → i+1 emits its start
 * when inside and the crossing point t = d(a)/(d(a) − d(b)) when the ends differ. The
 * result is drawn as the fan (v0, vᵢ, vᵢ₊₁). */
static void clip_triangle(Ctx *cx, const DrawState *ds, const Vert tri[3], const Vert *provoking) {
    int crossing = 0;
    for (int p = 0; p < 7; p++)
        for (int i = 0; i < 3; i++) crossing |= plane(p, &tri[i]) < 0;
#ifdef NO_CLIP
    for (int i = 0; i < 3; i++) if (tri[i].v[3] <= 0) return;
    crossing = 0;
#endif
    if (!crossing) {
        Vert t[3] = {tri[0], tri[1], tri[2]};
        unweight(cx, t, 3);
        triangle(cx, ds, t, provoking);
        return;
    }
    Vert poly[MAX_POLY], next[MAX_POLY];
    int n = 3;
    memcpy(poly, tri, 3 * sizeof(Vert));
    for (int p = 0; p < 7 && n > 0; p++) {
        int m = 0;
        for (int i = 0; i < n; i++) {
            const Vert *a = &poly[i], *b = &poly[(i + 1) % n];
            double da = plane(p, a), db = plane(p, b);
            if (da >= 0) next[m++] = *a;
            if ((da >= 0) != (db >= 0)) next[m++] = lerp(a, b, da / (da - db));
        }
        n = m;
        memcpy(poly, next, n * sizeof(Vert));
    }
    for (int i = 1; i + 1 < n; i++) {
        Vert t[3] = {poly[0], poly[i], poly[i + 1]};
        unweight(cx, t, 3);
        triangle(cx, ds, t, provoking);
    }
}

/* Liang–Barsky: the parameter interval [t0, t1] of the segment shrinks at every plane
 * one of its ends is outside of. */
static void clip_line(Ctx *cx, const DrawState *ds, const Vert seg[2], const Vert *provoking) {
    double t0 = 0, t1 = 1;
    for (int p = 0; p < 7; p++) {
        double da = plane(p, &seg[0]), db = plane(p, &seg[1]);
#ifdef NO_CLIP
        if (p > 0) break;
        if (da < 0 || db < 0) return;
#endif
        double t = da / (da != db ? da - db : 1.0);
        if (da < 0 && db >= 0) t0 = fmax(t0, t);
        if (da >= 0 && db < 0) t1 = fmin(t1, t);
        if (da < 0 && db < 0) t1 = -1;
    }
    if (t0 > t1) return;
    Vert s[2] = {lerp(&seg[0], &seg[1], t0), lerp(&seg[0], &seg[1], t1)};
    unweight(cx, s, 2);
    line(cx, ds, s, provoking);
}

/* ---------- the job ------------------------------------------------------------------------ */

/* A draw's state and material (GL's defaults are already filled in by the job). What
 * minirast cannot do — the stencil test, blend factors other than one and zero, blend
 * equations other than add, colour masks, wide lines — is not-supported. */
static void read_state(const Ctx *cx, const cJSON *d, DrawState *ds) {
    const cJSON *st = get(d, "state"), *dep = get(st, "depth"), *bl = get(st, "blend");
    const cJSON *m = get(d, "material");
    memset(ds, 0, sizeof *ds);
    ds->primitive = is(d, "primitive", "triangles") ? 3 : is(d, "primitive", "lines") ? 2 : 1;
    ds->cull_back = is(st, "cull", "back") || is(st, "cull", "front_and_back");
    ds->cull_front = is(st, "cull", "front") || is(st, "cull", "front_and_back");
    ds->ccw = is(st, "front_face", "ccw");
    ds->depth_test = cJSON_IsTrue(get(dep, "test"));
    ds->depth_write = cJSON_IsTrue(get(dep, "write"));
    static const char *funcs[] = {"never", "less", "equal", "lequal",
                                  "greater", "notequal", "gequal", "always"};
    for (int i = 0; i < 8; i++) if (is(dep, "func", funcs[i])) ds->depth_func = i;
    if (cJSON_IsTrue(get(get(st, "stencil"), "test"))) not_supported("the stencil test");
    ds->blend = cJSON_IsTrue(get(bl, "enabled"));
    if (ds->blend) {
        const char *keys[4] = {"src", "dst", "src_alpha", "dst_alpha"};
        int *slot[4] = {&ds->blend_src[0], &ds->blend_dst[0], &ds->blend_src[1], &ds->blend_dst[1]};
        for (int k = 0; k < 4; k++) {
            const cJSON *f = get(bl, keys[k]);
            if (cJSON_IsNull(f)) f = get(bl, keys[k % 2]);
            if (strcmp(f->valuestring, "one") && strcmp(f->valuestring, "zero"))
                not_supported("blend factors other than one and zero");
            *slot[k] = strcmp(f->valuestring, "one") == 0;
        }
        const cJSON *ea = get(bl, "equation_alpha");
        if (!is(bl, "equation", "add") || (!cJSON_IsNull(ea) && strcmp(ea->valuestring, "add")))
            not_supported("blend equations other than add");
        if (is(bl, "space", "encoded") && cx->encoding != 0)
            not_supported("blending of encoded values");
    }
    const cJSON *mask;
    cJSON_ArrayForEach(mask, get(st, "color_mask"))
        if (!cJSON_IsTrue(mask)) not_supported("colour masks");
    if (ds->primitive == 2 && lround(num(st, "line_width")) > 1) not_supported("wide lines");
    ds->point_size = num(st, "point_size");
    const cJSON *vp = get(st, "viewport");
    double full[4] = {0, 0, cx->W, cx->H};
    memcpy(ds->vp, full, sizeof full);
    if (!cJSON_IsNull(vp)) nums(vp, ds->vp, 4);
    nums(get(st, "depth_range"), ds->depth_range, 2);
    nums(get(m, "ambient"), ds->mat.A, 4);
    nums(get(m, "diffuse"), ds->mat.D, 4);
    nums(get(m, "specular"), ds->mat.S, 4);
    ds->mat.shininess = num(m, "shininess");
}

/* The largest value a draw's lighting can reach (the divisor of max-normalize): every
 * cosine, highlight, spot factor and attenuation set to 1, a_cs·A + Σ (I_A·A + I_D·D + I_S·S);
 * unlit, the largest RGB channel of the vertex colours. */
static double draw_hdr_max(const Ctx *cx, const DrawState *ds, const cJSON *colors) {
    double best = 0;
    if (!cx->phong) {
        const cJSON *c;
        cJSON_ArrayForEach(c, colors) {
            double rgba[4];
            nums(c, rgba, 4);
            for (int i = 0; i < 3; i++) best = fmax(best, rgba[i]);
        }
        return colors->child ? best : 1.0;
    }
    best = -INFINITY;
    for (int i = 0; i < 3; i++) {
        double t = cx->scene_ambient[i] * ds->mat.A[i];
        for (int k = 0; k < cx->nlights; k++) {
            const Light *L = &cx->lights[k];
            t += L->amb[i] * ds->mat.A[i] + L->dif[i] * ds->mat.D[i] + L->spec[i] * ds->mat.S[i];
        }
        best = fmax(best, t);
    }
    return best;
}

static void read_shading(Ctx *cx, const cJSON *job) {
    const cJSON *sh = get(job, "shading"), *cam = get(job, "camera"), *l;
    if (is(sh, "model", "phong")) cx->phong = 1;
    else if (!is(sh, "model", "unlit"))
        not_supported("only the unlit and phong shading models");
    if (cx->phong && !is(sh, "color_material", "none")) not_supported("glColorMaterial");
    cx->per_vertex = is(sh, "frequency", "per-vertex");
    cx->interp = is(sh, "interpolation", "noperspective") ? 1
               : is(sh, "interpolation", "flat")          ? 2 : 0;
    cx->hdr = is(sh, "hdr", "max-normalize") ? 1 : is(sh, "hdr", "none") ? 2 : 0;
    cx->local_viewer = is(sh, "viewer", "local");
    nums(get(sh, "scene_ambient"), cx->scene_ambient, 3);
    nums(get(cam, "eye"), cx->eye, 3);
    nums(get(cam, "viewer_direction"), cx->viewer_dir, 3);
    cJSON_ArrayForEach(l, get(job, "lights")) {
        if (!cx->phong) break;
        if (cx->nlights == MAX_LIGHTS) not_supported("more than 8 lights");
        Light *L = &cx->lights[cx->nlights++];
        L->type = is(l, "type", "directional") ? 0 : is(l, "type", "point") ? 1 : 2;
        if (L->type == 2 && !is(l, "spot_model", "gl")) not_supported("Mitsuba's spotlights");
        if (L->type != 1) nums(get(l, "direction"), L->dir, 3);
        if (L->type != 0) nums(get(l, "position"), L->pos, 3);
        nums(get(l, "ambient"), L->amb, 3);
        nums(get(l, "diffuse"), L->dif, 3);
        nums(get(l, "specular"), L->spec, 3);
        nums(get(l, "attenuation"), L->att, 3);
        L->cutoff_deg = num(l, "spot_cutoff_deg");
        L->exponent = num(l, "spot_exponent");
    }
}

/* One draw: vertex stage for every vertex, then each primitive in order through culling,
 * clipping and rasterization. With noperspective, clip-space attributes are carried as f·w
 * and divided by w after clipping, so that a clipped vertex gets the screen-linear value
 * of the original primitive there. */
static void draw(Ctx *cx, const cJSON *d, const double P[16], const double V[16]) {
    DrawState ds;
    read_state(cx, d, &ds);
    double M[16], PV[16], MVP[16], N[9];
    mat4(get(d, "model"), M);
    mul4(P, V, PV);
    mul4(PV, M, MVP);
    normal_matrix(M, N);
    const cJSON *pos = get(d, "positions"), *col = get(d, "colors"), *nor = get(d, "normals");
    if (cx->phong && cJSON_IsNull(nor)) fail("job: the phong model needs normals");
    int n = cJSON_GetArraySize(pos);
    Vert *vs = calloc((size_t)n, sizeof(Vert));
    const cJSON *pe = pos->child, *ce = col->child, *ne = cJSON_IsNull(nor) ? NULL : nor->child;
    for (int i = 0; i < n; i++, pe = pe->next, ce = ce->next) {
        double x[4], nrm[3] = {0, 0, 0}, *v = vs[i].v, world[4];
        nums(pe, x, 4);
        nums(ce, v + COLOR, 4);
        if (ne) nums(ne, nrm, 3), ne = ne->next;
        for (int r = 0; r < 4; r++) {
            v[CLIP + r] = world[r] = 0;
            for (int c = 0; c < 4; c++) {
                v[CLIP + r] += MVP[4 * r + c] * x[c];
                world[r] += M[4 * r + c] * x[c];
            }
        }
        for (int r = 0; r < 3; r++) {
            v[WORLD + r] = world[r] / (world[3] != 0 ? world[3] : 1.0);
            v[NORMAL + r] = N[3 * r] * nrm[0] + N[3 * r + 1] * nrm[1] + N[3 * r + 2] * nrm[2];
        }
        normalize3(v + NORMAL); /* GL_NORMALIZE: unit at the vertex, again per fragment */
        if (cx->phong && cx->per_vertex && ds.primitive == 3) { /* Gouraud: light here */
            double lit[4];
            phong(cx, &ds.mat, v + WORLD, v + NORMAL, lit);
            apply_hdr(cx, lit);
            memcpy(v + COLOR, lit, sizeof lit);
        }
        if (cx->interp == 1) for (int a = COLOR; a < NV; a++) v[a] *= v[3];
    }
    const cJSON *prim;
    cJSON_ArrayForEach(prim, get(d, "indices")) {
        Vert pv[3];
        int k = 0;
        const cJSON *ix;
        cJSON_ArrayForEach(ix, prim) if (k < 3) pv[k++] = vs[ix->valueint];
        if (k != ds.primitive) fail("job: wrong number of indices for the primitive");
        if (culled(pv, k)) continue;
        Vert provoking = pv[k - 1];
        unweight(cx, &provoking, 1);
        if (k == 3) clip_triangle(cx, &ds, pv, &provoking);
        else if (k == 2) clip_line(cx, &ds, pv, &provoking);
        else {
            int in = 1;
            for (int p = 0; p < 7; p++) in &= plane(p, &pv[0]) >= 0;
            unweight(cx, pv, 1);
            if (in) point(cx, &ds, &pv[0]);
        }
    }
    free(vs);
}

/* ---------- image files ----------------------------------------------------------------- */

/* Little-endian writers: 32-bit integers, float32, 64-bit integers. */
static void put32(FILE *f, uint32_t u) {
    unsigned char b[4] = {u & 255, (u >> 8) & 255, (u >> 16) & 255, u >> 24};
    fwrite(b, 1, 4, f);
}
static void putf(FILE *f, double v) {
    float x = (float)v;
    uint32_t u;
    memcpy(&u, &x, 4);
    put32(f, u);
}
static void put64(FILE *f, uint64_t u) { put32(f, (uint32_t)u), put32(f, (uint32_t)(u >> 32)); }

/* PFM: "PF\n<W> <H>\n-1.0\n", then RGB float32 little-endian, the bottom row first.
 * (PFM has no alpha.) */
static void write_pfm(const Ctx *cx, const char *path) {
    FILE *f = fopen(path, "wb");
    if (!f) fail("cannot write the output file");
    fprintf(f, "PF\n%d %d\n-1.0\n", cx->W, cx->H);
    for (size_t p = 0; p < (size_t)cx->W * cx->H; p++)
        for (int c = 0; c < 3; c++) putf(f, cx->color[4 * p + c]);
    fclose(f);
}

/* The depth buffer as a one-channel PFM: "Pf\n<W> <H>\n-1.0\n", then float32
 * little-endian, the bottom row first: window depth as the buffer stores it. */
static void write_depth_pfm(const Ctx *cx, const char *path) {
    FILE *f = fopen(path, "wb");
    if (!f) fail("cannot write the depth file");
    fprintf(f, "Pf\n%d %d\n-1.0\n", cx->W, cx->H);
    for (size_t p = 0; p < (size_t)cx->W * cx->H; p++) putf(f, cx->depth[p]);
    fclose(f);
}

/* One OpenEXR header attribute: name, type, size, value. */
static void attr(FILE *f, const char *name, const char *type, uint32_t size) {
    fwrite(name, 1, strlen(name) + 1, f);
    fwrite(type, 1, strlen(type) + 1, f);
    put32(f, size);
}

/* OpenEXR, the simplest kind: one part, scanlines, no compression, float32 channels A, B,
 * G, R and, with_z, Z (the depth buffer) — alphabetical, as the format wants. After the
 * header, a table of each scanline's file offset; each scanline is its y (0 at the top),
 * its byte count and the channels' values one after the other. */
static void write_exr(const Ctx *cx, const char *path, int with_z) {
    FILE *f = fopen(path, "wb");
    if (!f) fail("cannot write the output file");
    const unsigned char magic[4] = {0x76, 0x2f, 0x31, 0x01};
    const char *names = with_z ? "ABGRZ" : "ABGR";
    uint32_t nch = (uint32_t)strlen(names);
    fwrite(magic, 1, 4, f);
    put32(f, 2); /* version 2, single-part scanline */
    attr(f, "channels", "chlist", nch * 18 + 1);
    for (const char *c = names; *c; c++) {
        fputc(*c, f), fputc(0, f);
        put32(f, 2); /* FLOAT */
        put32(f, 0); /* pLinear and three reserved bytes */
        put32(f, 1), put32(f, 1); /* x and y sampling */
    }
    fputc(0, f);
    attr(f, "compression", "compression", 1), fputc(0, f);
    for (int k = 0; k < 2; k++) {
        attr(f, k ? "displayWindow" : "dataWindow", "box2i", 16);
        put32(f, 0), put32(f, 0), put32(f, (uint32_t)cx->W - 1), put32(f, (uint32_t)cx->H - 1);
    }
    attr(f, "lineOrder", "lineOrder", 1), fputc(0, f);
    attr(f, "pixelAspectRatio", "float", 4), putf(f, 1.0);
    attr(f, "screenWindowCenter", "v2f", 8), putf(f, 0.0), putf(f, 0.0);
    attr(f, "screenWindowWidth", "float", 4), putf(f, 1.0);
    fputc(0, f);
    uint64_t start = (uint64_t)ftell(f) + 8 * (uint64_t)cx->H;
    uint64_t line = 8 + 4 * (uint64_t)nch * (uint64_t)cx->W;
    for (int y = 0; y < cx->H; y++) put64(f, start + (uint64_t)y * line);
    for (int y = 0; y < cx->H; y++) {
        const double *row = cx->color + (size_t)(cx->H - 1 - y) * cx->W * 4;
        const double *zrow = cx->depth + (size_t)(cx->H - 1 - y) * cx->W;
        put32(f, (uint32_t)y), put32(f, (uint32_t)(line - 8));
        for (int c = 3; c >= 0; c--) /* A, B, G, R */
            for (int x = 0; x < cx->W; x++) putf(f, row[4 * x + c]);
        if (with_z)
            for (int x = 0; x < cx->W; x++) putf(f, zrow[x]);
    }
    fclose(f);
}

/* PNG: 8-bit RGBA, the top row first; each value floor(255·clamp(v, 0, 1) + ½). */
static void write_png(const Ctx *cx, const char *path) {
    FILE *f = fopen(path, "wb");
    if (!f) fail("cannot write the output file");
    png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, NULL, NULL, NULL);
    png_infop info = png_create_info_struct(png);
    if (setjmp(png_jmpbuf(png))) fail("libpng failed");
    png_init_io(png, f);
    png_set_IHDR(png, info, (png_uint_32)cx->W, (png_uint_32)cx->H, 8, PNG_COLOR_TYPE_RGBA,
                 PNG_INTERLACE_NONE, PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
    png_write_info(png, info);
    unsigned char *row = malloc((size_t)cx->W * 4);
    for (int y = cx->H - 1; y >= 0; y--) {
        const double *src = cx->color + (size_t)y * cx->W * 4;
        for (int x = 0; x < cx->W * 4; x++) row[x] = (unsigned char)floor(255.0 * clamp01(src[x]) + 0.5);
        png_write_row(png, row);
    }
    png_write_end(png, NULL);
    png_destroy_write_struct(&png, &info);
    free(row);
    fclose(f);
}

#ifdef ROWS_BOTTOM_UP
/* Swap rows y and H − 1 − y of a buffer of H rows of n values each. */
static void flip_rows(double *buf, int n, int H) {
    for (int y = 0; y < H / 2; y++)
        for (size_t x = 0; x < (size_t)n; x++) {
            double *a = buf + (size_t)y * n + x, *b = buf + (size_t)(H - 1 - y) * n + x, t = *a;
            *a = *b, *b = t;
        }
}
#endif

int main(int argc, char **argv) {
    if (argc != 2) { fprintf(stderr, "usage: %s job.json\n", argv[0]); return 2; }
    FILE *f = fopen(argv[1], "rb");
    if (!f) fail("cannot open the job file");
    fseek(f, 0, SEEK_END);
    long size = ftell(f);
    fseek(f, 0, SEEK_SET);
    char *text = malloc((size_t)size + 1);
    if (fread(text, 1, (size_t)size, f) != (size_t)size) fail("cannot read the job file");
    text[size] = 0;
    fclose(f);
    cJSON *job = cJSON_Parse(text);
    free(text);
    if (!job) fail("the job is not valid JSON");
    int version = (int)num(job, "version");
    if (version != 1 && version != 2) not_supported("job versions other than 1 and 2");

    Ctx cx;
    memset(&cx, 0, sizeof cx);
    const cJSON *out = get(job, "output");
    cx.W = (int)num(out, "width");
    cx.H = (int)num(out, "height");
    cx.unorm8 = is(out, "format", "unorm8");
    cx.encoding = is(out, "encoding", "srgb") ? 1 : is(out, "encoding", "gamma") ? 2 : 0;
    cx.gamma = num(out, "gamma");
    int png = is(out, "file_format", "png"), exr = is(out, "file_format", "exr");
    if (!png && !exr && !is(out, "file_format", "pfm"))
        not_supported("file formats other than pfm, exr and png");
    const cJSON *depth_format = cJSON_GetObjectItemCaseSensitive(out, "depth_format");
    if (depth_format && !is(out, "depth_format", "float32"))
        not_supported("fixed-point depth buffers (its depth buffer is 32-bit float)");
    read_shading(&cx, job);

    size_t n = (size_t)cx.W * cx.H;
    cx.color = malloc(n * 4 * sizeof(double));
    cx.depth = malloc(n * sizeof(double));
    double clear[4], P[16], V[16];
    nums(get(out, "clear_color"), clear, 4);
    for (size_t p = 0; p < n; p++) {
        for (int c = 0; c < 4; c++)
            cx.color[4 * p + c] = store1(&cx, c == 3 ? clear[c] : encode1(&cx, clear[c]));
        cx.depth[p] = (double)(float)num(out, "clear_depth"); /* as stored */
    }
    const cJSON *cam = get(job, "camera"), *d;
    mat4(get(cam, "projection"), P);
    mat4(get(cam, "view"), V);
    cx.hdr_max = -INFINITY;
    cJSON_ArrayForEach(d, get(job, "draws")) {
        DrawState ds;
        read_state(&cx, d, &ds);
        cx.hdr_max = fmax(cx.hdr_max, draw_hdr_max(&cx, &ds, get(d, "colors")));
    }
    cJSON_ArrayForEach(d, get(job, "draws")) draw(&cx, d, P, V);

    const char *path = get(out, "path")->valuestring;
#ifdef ROWS_BOTTOM_UP
    /* the writers turn window rows (row 0 at the bottom) into file rows (top first);
     * turned here beforehand, the files come out bottom row first */
    flip_rows(cx.color, cx.W * 4, cx.H);
    flip_rows(cx.depth, cx.W, cx.H);
#endif
    /* version 2: the depth buffer where output.depth says (the EXR's Z, or its own PFM) */
    const cJSON *depth_out = version == 2 ? get(out, "depth") : NULL;
    int z_in_exr = depth_out && is(depth_out, "file_format", "exr-z");
    if (depth_out && !z_in_exr && !is(depth_out, "file_format", "pfm"))
        not_supported("depth file formats other than pfm and exr-z");
    if (png) write_png(&cx, path);
    else if (exr) write_exr(&cx, path, z_in_exr);
    else write_pfm(&cx, path);
    if (depth_out && !z_in_exr) write_depth_pfm(&cx, get(depth_out, "path")->valuestring);
    cJSON_Delete(job);
    free(cx.color);
    free(cx.depth);
    return 0;
}
