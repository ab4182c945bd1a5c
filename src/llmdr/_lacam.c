/*
 * llmdr._lacam: the compiled inner loops of llmdr: the LaCAM / LaCAM* search of llmdr.lacam
 * (search), one PIBT step of llmdr.pibt (pibt_step), the BFS distance field of llmdr.distances
 * (bfs_grid), the local joint search of llmdr.joint (joint_search), the observation windows of
 * llmdr.observations with the learned policy's window memo (observe, memo_find, memo_put), the lead's
 * bounded cost field of llmdr.strategies (cost_field, lead_field), a knot's BFS levels of llmdr.knots
 * (bfs_levels), the step rules of llmdr.env (resolve_conflicts) and the sampling noise
 * (seeded_uniform). Each has a pure-Python twin that gives the same result (tests compare them).
 *
 * The same algorithm as the Python search in lacam.py (Okumura, AAAI 2023 and IJCAI 2023):
 * depth-first search over configurations, each high-level node holding a FIFO of low-level
 * constraints (the next cell of the first k agents in the node's order), PIBT filling in the
 * other agents, LaCAM2's swap technique inside PIBT, re-insertion of known configurations with a
 * rare random restart, and LaCAM*'s rewiring of shorter paths after the first solution. It is
 * written from the papers' pseudo-code; only the inner loop is here, Python keeps the input
 * checks, the split into independent groups and the result type.
 *
 * search(nbr, starts, goals, dist, seed, node_limit, time_limit, refine, swap)
 *   nbr   : (V * 5) int64, neighbour of each cell per action (action 0 = stay), -1 = none
 *   starts, goals : (N) int64 flat cells
 *   dist  : (N * V) int32 distance of each cell to agent i's goal (>= 1 << 29: unreachable)
 *   seed  : random seed; node_limit : most high-level nodes (< 0: none)
 *   time_limit : seconds for the first solution; refine : extra seconds of LaCAM*
 *   swap  : 1 to use the swap technique
 *   rotations : 0 for no rotation (agents moving round a cycle of cells, each into the cell the next one
 *           leaves), which POGEMA's priority rule cannot execute: one agent of such a cycle that has a free
 *           neighbour cell moves there instead (the cycle becomes a chain), else its agents stay, and a
 *           configuration whose constraint moves an agent round one is left out; PIBT also tries, among
 *           cells as near the goal, one that a higher-indexed agent holds last (the rule would make it a
 *           wait); the search stays
 *           complete over the configurations reached without a rotation (optional, default 1)
 * returns (status, plan, nodes, refined): status 0 solved, 1 unsolvable, 2 timeout; plan a bytes
 * object of (T + 1) * N int64 cells (None unless solved).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#define RESTART_RATE 0.001
#define UNREACH (1 << 29)

typedef struct {
    int32_t parent, agent, cell, depth, next; /* low-level constraint; next: FIFO link */
} LNode;

typedef struct {
    int32_t parent, g, h, lhead, ltail;
    int32_t nsucc, csucc;
    int32_t *succ;
    uint64_t hash;
} HNode;

typedef struct {
    /* problem */
    int N, V;
    int32_t *deg, *adj; /* adj[v * 4 + k] */
    const int32_t *dist;
    int32_t *goals;
    /* nodes */
    HNode *nodes;
    int32_t *configs, *orders;
    float *prios;
    int64_t nnodes, cnodes;
    LNode *lnodes;
    int64_t nl, cl;
    int32_t *table;
    int64_t tcap, tused;
    int32_t *open;
    int64_t nopen, copen;
    /* PIBT scratch */
    int32_t *occ_now, *occ_next, *v_now, *v_next, *cands, *sort_tmp;
    float *tie;
    int swap;
    int rotations;       /* 0: no rotation (see stall_rotations) */
    int32_t *rot_mark;   /* stall_rotations' scratch, one entry per agent */
    uint64_t rng;
    int64_t max_nodes;
    int oom;
} S;

static uint64_t rnd(S *s) {
    uint64_t x = s->rng;
    x ^= x << 13;
    x ^= x >> 7;
    x ^= x << 17;
    return s->rng = x;
}

static float rndf(S *s) { return (float)((rnd(s) >> 40) * (1.0 / 16777216.0)); }

static double now_s(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

static int32_t D(S *s, int i, int v) { return s->dist[(int64_t)i * s->V + v]; }

static uint64_t hash_config(const int32_t *c, int n) {
    uint64_t h = 1469598103934665603ULL;
    for (int i = 0; i < n; ++i) {
        h ^= (uint64_t)(uint32_t)c[i];
        h *= 1099511628211ULL;
        h ^= h >> 29;
    }
    return h ? h : 1;
}

static int grow(void **p, int64_t *cap, int64_t need, size_t size) {
    if (need <= *cap) return 0;
    int64_t c = *cap ? *cap : 64;
    while (c < need) c *= 2;
    void *q = realloc(*p, (size_t)c * size);
    if (!q) return -1;
    *p = q;
    *cap = c;
    return 0;
}

/* ---------------------------------------------------------------- the explored table */

static int64_t table_find(S *s, const int32_t *c, uint64_t h) {
    int64_t mask = s->tcap - 1, k = (int64_t)(h & (uint64_t)mask);
    while (s->table[k] >= 0) {
        int32_t id = s->table[k];
        if (s->nodes[id].hash == h && !memcmp(s->configs + (int64_t)id * s->N, c, sizeof(int32_t) * s->N)) return id;
        k = (k + 1) & mask;
    }
    return -1 - k;
}

static int table_insert(S *s, int32_t id) {
    if (2 * (s->tused + 1) > s->tcap) {
        int64_t old = s->tcap;
        int32_t *ot = s->table;
        s->tcap = old ? old * 2 : 1024;
        s->table = malloc(sizeof(int32_t) * s->tcap);
        if (!s->table) return -1;
        memset(s->table, 0xff, sizeof(int32_t) * s->tcap);
        s->tused = 0;
        for (int64_t k = 0; k < old; ++k)
            if (ot[k] >= 0) table_insert(s, ot[k]);
        free(ot);
    }
    int64_t k = table_find(s, s->configs + (int64_t)id * s->N, s->nodes[id].hash);
    if (k >= 0) return 0;
    s->table[-1 - k] = id;
    s->tused++;
    return 0;
}

/* ---------------------------------------------------------------- nodes */

static int32_t push_lnode(S *s, int32_t parent, int32_t agent, int32_t cell, int32_t depth) {
    if (grow((void **)&s->lnodes, &s->cl, s->nl + 1, sizeof(LNode))) return -1;
    LNode *l = &s->lnodes[s->nl];
    l->parent = parent, l->agent = agent, l->cell = cell, l->depth = depth, l->next = -1;
    return (int32_t)s->nl++;
}

static void lqueue_push(S *s, HNode *h, int32_t l) {
    if (h->ltail >= 0) s->lnodes[h->ltail].next = l;
    else h->lhead = l;
    h->ltail = l;
}

/* whether agent a comes before agent b: higher priority first, then the lower index */
static int before(const float *pr, int32_t a, int32_t b) { return pr[a] > pr[b] || (pr[a] == pr[b] && a < b); }

/* sort the n agents of ord by priority (a stable merge sort; tmp holds n entries) */
static void sort_order(int32_t *ord, int32_t *tmp, int n, const float *pr) {
    for (int w = 1; w < n; w *= 2) {
        for (int lo = 0; lo < n; lo += 2 * w) {
            int mid = lo + w < n ? lo + w : n, hi = lo + 2 * w < n ? lo + 2 * w : n;
            int a = lo, b = mid, k = lo;
            while (a < mid && b < hi) tmp[k++] = before(pr, ord[b], ord[a]) ? ord[b++] : ord[a++];
            while (a < mid) tmp[k++] = ord[a++];
            while (b < hi) tmp[k++] = ord[b++];
        }
        memcpy(ord, tmp, sizeof(int32_t) * n);
    }
}

/* a new node holding configuration c (copied) with parent p; returns its id or -1 on no memory */
static int32_t new_node(S *s, const int32_t *c, int32_t p, uint64_t h) {
    int N = s->N;
    int64_t id = s->nnodes;
    int64_t cap = s->cnodes;
    if (grow((void **)&s->nodes, &cap, id + 1, sizeof(HNode))) return -1;
    if (cap != s->cnodes) {
        int64_t c2 = s->cnodes;
        if (grow((void **)&s->configs, &c2, cap, sizeof(int32_t) * N)) return -1;
        c2 = s->cnodes;
        if (grow((void **)&s->orders, &c2, cap, sizeof(int32_t) * N)) return -1;
        c2 = s->cnodes;
        if (grow((void **)&s->prios, &c2, cap, sizeof(float) * N)) return -1;
        s->cnodes = cap;
    }
    HNode *n = &s->nodes[id];
    int32_t *cfg = s->configs + id * N, *ord = s->orders + id * N;
    float *pr = s->prios + id * N;
    memcpy(cfg, c, sizeof(int32_t) * N);
    int32_t hv = 0;
    for (int i = 0; i < N; ++i) {
        int32_t d = D(s, i, c[i]);
        if (d > hv) hv = d;
        if (p < 0) pr[i] = (float)d / (float)N;
        else {
            float q = s->prios[(int64_t)p * N + i];
            pr[i] = d != 0 ? q + 1.0f : q - (float)(int)q;
        }
        ord[i] = i;
    }
    sort_order(ord, s->sort_tmp, N, pr);
    n->parent = p;
    n->g = p < 0 ? 0 : s->nodes[p].g + 1;
    n->h = hv;
    n->lhead = n->ltail = -1;
    n->nsucc = n->csucc = 0;
    n->succ = NULL;
    n->hash = h;
    s->nnodes++;
    int32_t root = push_lnode(s, -1, -1, -1, 0);
    if (root < 0) return -1;
    lqueue_push(s, n, root);
    if (table_insert(s, (int32_t)id)) return -1;
    return (int32_t)id;
}

/* add the edge from -> to once; check 0: "to" is a node created just now, so no edge leads to it yet */
static int add_succ(HNode *from, int32_t to, int check) {
    if (check)
        for (int k = 0; k < from->nsucc; ++k)
            if (from->succ[k] == to) return 0;
    if (from->nsucc == from->csucc) {
        int c = from->csucc ? from->csucc * 2 : 4;
        int32_t *q = realloc(from->succ, sizeof(int32_t) * c);
        if (!q) return -1;
        from->succ = q;
        from->csucc = c;
    }
    from->succ[from->nsucc++] = to;
    return 0;
}

static int push_open(S *s, int32_t id) {
    if (grow((void **)&s->open, &s->copen, s->nopen + 1, sizeof(int32_t))) return -1;
    s->open[s->nopen++] = id;
    return 0;
}

/* ---------------------------------------------------------------- PIBT with swap */

static int ahead(S *s, int v_pusher, int v_puller, int *last) {
    int n = 0;
    for (int k = 0; k < s->deg[v_puller]; ++k) {
        int u = s->adj[v_puller * 4 + k];
        int a = s->occ_now[u];
        if (u == v_pusher || (s->deg[u] == 1 && a >= 0 && s->goals[a] == u)) continue;
        ++n;
        *last = u;
    }
    return n;
}

static int swap_required(S *s, int pusher, int puller, int v_pusher, int v_puller) {
    int tmp = -1, guard = 0;
    while (D(s, pusher, v_puller) < D(s, pusher, v_pusher)) {
        int n = ahead(s, v_pusher, v_puller, &tmp);
        if (n >= 2) return 0;
        if (n <= 0 || ++guard > s->V) break;
        v_pusher = v_puller;
        v_puller = tmp;
    }
    return D(s, puller, v_pusher) < D(s, puller, v_puller) &&
           (D(s, pusher, v_pusher) == 0 || D(s, pusher, v_puller) < D(s, pusher, v_pusher));
}

static int swap_possible(S *s, int v_pusher_origin, int v_puller_origin) {
    int v_pusher = v_pusher_origin, v_puller = v_puller_origin, tmp = -1, guard = 0;
    while (v_puller != v_pusher_origin && ++guard <= s->V) {
        int n = ahead(s, v_pusher, v_puller, &tmp);
        if (n >= 2) return 1;
        if (n <= 0) return 0;
        v_pusher = v_puller;
        v_puller = tmp;
    }
    return 0;
}

static int swap_agent_of(S *s, int i, const int32_t *c) {
    int vi = s->v_now[i];
    if (c[0] == vi) return -1;
    int j = s->occ_now[c[0]];
    if (j >= 0 && s->v_next[j] < 0 && swap_required(s, i, j, vi, s->v_now[j]) && swap_possible(s, s->v_now[j], vi))
        return j;
    for (int k = 0; k < s->deg[vi]; ++k) {
        int u = s->adj[vi * 4 + k];
        int a = s->occ_now[u];
        if (a < 0 || c[0] == u) continue;
        if (swap_required(s, a, i, vi, c[0]) && swap_possible(s, c[0], vi)) return a;
    }
    return -1;
}

static int pibt(S *s, int i) {
    int vi = s->v_now[i], K = s->deg[vi];
    int32_t *c = s->cands + (int64_t)i * 5;
    for (int k = 0; k < K; ++k) {
        int u = s->adj[vi * 4 + k];
        c[k] = u;
        s->tie[u] = rndf(s);
    }
    c[K] = vi;
    if (!s->rotations)  /* POGEMA's rule: among cells as near the goal, one a higher index holds comes last */
        for (int k = 0; k < K; ++k) s->tie[c[k]] = 0.5f * s->tie[c[k]] + (s->occ_now[c[k]] > i ? 0.5f : 0.0f);
    for (int a = 1; a <= K; ++a) { /* insertion sort by distance + tie */
        int32_t x = c[a];
        float kx = (float)D(s, i, x) + s->tie[x];
        int b = a - 1;
        while (b >= 0 && (float)D(s, i, c[b]) + s->tie[c[b]] > kx) {
            c[b + 1] = c[b];
            --b;
        }
        c[b + 1] = x;
    }
    int sw = s->swap ? swap_agent_of(s, i, c) : -1;
    if (sw >= 0)
        for (int a = 0, b = K; a < b; ++a, --b) {
            int32_t t = c[a];
            c[a] = c[b];
            c[b] = t;
        }
    for (int k = 0; k <= K; ++k) {
        int u = c[k];
        if (s->occ_next[u] >= 0) continue;
        int ak = s->occ_now[u];
        if (ak >= 0 && s->v_next[ak] == vi) continue;
        s->occ_next[u] = i;
        s->v_next[i] = u;
        if (ak >= 0 && ak != i && s->v_next[ak] < 0 && !pibt(s, ak)) continue;
        if (k == 0 && sw >= 0 && s->v_next[sw] < 0 && s->occ_next[vi] < 0) {
            s->v_next[sw] = vi;
            s->occ_next[vi] = sw;
        }
        return 1;
    }
    s->occ_next[vi] = i;
    s->v_next[i] = vi;
    return 0;
}

static void pibt_clear(S *s) {
    for (int i = 0; i < s->N; ++i) {
        if (s->v_now[i] >= 0) s->occ_now[s->v_now[i]] = -1;
        if (s->v_next[i] >= 0) s->occ_next[s->v_next[i]] = -1;
    }
}

static int constrained(const S *s, int32_t l, int a) { /* whether constraint l (or one above it) fixes agent a */
    for (int32_t x = l; x >= 0 && s->lnodes[x].agent >= 0; x = s->lnodes[x].parent)
        if (s->lnodes[x].agent == a) return 1;
    return 0;
}

/* Open the rotation through agent `cycle` into a chain: the first agent on it (from `cycle` on) that constraint l
 * leaves free and that has a free neighbour cell (no agent on it now or next) moves there instead, its nearest
 * to its goal (ties: action order); the agent behind it still enters its cell. 0 when none can. */
static int open_rotation(S *s, int32_t l, int cycle) {
    int b = cycle;
    do {
        int vb = s->v_now[b], best = -1;
        if (!constrained(s, l, b))
            for (int k = 0; k < s->deg[vb]; ++k) {
                int u = s->adj[vb * 4 + k];
                if (s->occ_now[u] < 0 && s->occ_next[u] < 0 && (best < 0 || D(s, b, u) < D(s, b, best))) best = u;
            }
        if (best >= 0) {
            s->occ_next[s->v_next[b]] = -1;
            s->v_next[b] = best;
            s->occ_next[best] = b;
            return 1;
        }
        b = s->occ_now[s->v_next[b]];
    } while (b != cycle);
    return 0;
}

/* The rotations of the step from v_now to v_next (occ_now set): following each moving agent to the agent whose
 * cell it enters comes back to it. The agents of each one stay instead (no one else enters their cells: each is
 * the next cell of the agent behind it only); 1 when constraint l moves one of them (the configuration is left
 * out). Each agent is walked once (mark 0 new, 1 on this walk, 2 done). */
static int stall_rotations(S *s, int32_t l) {
    int32_t *mark = s->rot_mark;
    memset(mark, 0, sizeof(int32_t) * (size_t)s->N);
    for (int i = 0; i < s->N; ++i) {
        int a = i;
        while (a >= 0 && !mark[a] && s->v_next[a] != s->v_now[a]) {
            mark[a] = 1;
            a = s->occ_now[s->v_next[a]];
        }
        int cycle = a >= 0 && mark[a] == 1 ? a : -1;  /* an agent of the cycle the walk closed */
        for (int b = i; b >= 0 && mark[b] == 1;) {
            int nb = s->occ_now[s->v_next[b]];
            mark[b] = 2;
            b = nb;
        }
        if (cycle < 0) continue;
        if (open_rotation(s, l, cycle)) continue;
        int b = cycle;
        do {
            if (constrained(s, l, b)) return 1;
            b = s->occ_now[s->v_next[b]];
        } while (b != cycle);
        do {  /* everyone on it stays: the cycle's cells are the same cells, each now its own agent's */
            int nb = s->occ_now[s->v_next[b]];
            s->v_next[b] = s->v_now[b];
            s->occ_next[s->v_now[b]] = b;
            b = nb;
        } while (b != cycle);
    }
    return 0;
}

/* the configuration made under constraint l at node id, in s->v_next; 0 when it cannot be honoured */
static int new_config(S *s, int32_t id, int32_t l) {
    int N = s->N;
    const int32_t *cfg = s->configs + (int64_t)id * N, *ord = s->orders + (int64_t)id * N;
    for (int i = 0; i < N; ++i) {
        s->v_now[i] = cfg[i];
        s->v_next[i] = -1;
        s->occ_now[cfg[i]] = i;
    }
    int ok = 1;
    for (int32_t x = l; x >= 0 && ok; x = s->lnodes[x].parent) {
        LNode *c = &s->lnodes[x];
        if (c->agent < 0) break;
        if (s->occ_next[c->cell] >= 0) ok = 0;
        else {
            int pre = cfg[c->agent], other = s->occ_now[c->cell];
            if (s->occ_next[pre] >= 0 && other >= 0 && s->occ_next[pre] == other) ok = 0;
            else {
                s->v_next[c->agent] = c->cell;
                s->occ_next[c->cell] = c->agent;
            }
        }
    }
    for (int k = 0; k < N && ok; ++k) {
        int a = ord[k];
        if (s->v_next[a] < 0 && !pibt(s, a)) ok = 0;
    }
    for (int i = 0; i < N && ok; ++i) /* moves of fixed agents are legal by construction; check anyway */
        if (s->v_next[i] < 0) ok = 0;
    if (ok && !s->rotations && stall_rotations(s, l)) ok = 0;
    return ok;
}

static int expand_low(S *s, int32_t id, int32_t l) {
    HNode *h = &s->nodes[id];
    int depth = s->lnodes[l].depth;
    if (depth >= s->N) return 0;
    int i = s->orders[(int64_t)id * s->N + depth];
    int v = s->configs[(int64_t)id * s->N + i];
    int C[5], K = s->deg[v];
    for (int k = 0; k < K; ++k) C[k] = s->adj[v * 4 + k];
    C[K] = v;
    for (int k = K; k > 0; --k) { /* shuffle */
        int j = (int)(rnd(s) % (uint64_t)(k + 1));
        int t = C[k];
        C[k] = C[j];
        C[j] = t;
    }
    for (int k = 0; k <= K; ++k) {
        int32_t x = push_lnode(s, l, i, C[k], depth + 1);
        if (x < 0) return -1;
        h = &s->nodes[id];
        lqueue_push(s, h, x);
    }
    return 0;
}

/* LaCAM*: shorter depths propagated from `from` along known edges */
/* LaCAM*'s rewrite after the edge from -> to was added: lower the costs reached through it, breadth first.
 * Every other edge u -> v already has g(v) <= g(u) + 1 (each lowered g is passed on to all successors, and a new
 * node starts at its parent's g + 1), so of from's successors only `to` can gain: the search starts there. */
static int rewrite(S *s, int32_t from, int32_t to, int32_t goal) {
    HNode *first = &s->nodes[to];
    if (s->nodes[from].g + 1 >= first->g) return 0;
    first->g = s->nodes[from].g + 1;
    first->parent = from;
    if (goal >= 0 && first->g + first->h < s->nodes[goal].g + s->nodes[goal].h && push_open(s, to)) return -1;
    int32_t *q = NULL;
    int64_t cq = 0, head = 0, tail = 0;
    if (grow((void **)&q, &cq, 1, sizeof(int32_t))) return -1;
    q[tail++] = to;
    while (head < tail) {
        HNode *u = &s->nodes[q[head++]];
        for (int k = 0; k < u->nsucc; ++k) {
            int32_t vid = u->succ[k];
            HNode *v = &s->nodes[vid];
            if (u->g + 1 < v->g) {
                v->g = u->g + 1;
                v->parent = (int32_t)(u - s->nodes);
                if (grow((void **)&q, &cq, tail + 1, sizeof(int32_t))) { free(q); return -1; }
                q[tail++] = vid;
                if (goal >= 0 && v->g + v->h < s->nodes[goal].g + s->nodes[goal].h && push_open(s, vid)) { free(q); return -1; }
            }
        }
    }
    free(q);
    return 0;
}

static int is_goal(S *s, const int32_t *c) {
    for (int i = 0; i < s->N; ++i)
        if (c[i] != s->goals[i]) return 0;
    return 1;
}

/* the search loop; returns 0 solved, 1 unsolvable, 2 timeout, -1 no memory; *goal the goal node */
static int run(S *s, double t_first, double t_refine, int64_t node_limit, int32_t *goal_out, int *refined) {
    int N = s->N;
    int32_t goal = -1, first_g = -1;
    int32_t *cfg = malloc(sizeof(int32_t) * N);
    if (!cfg) return -1;
    int64_t it = 0;
    double deadline = t_first;
    int status = 1;
    while (s->nopen > 0) {
        if ((it++ & 63) == 0) {
            double t = now_s();
            if (t > deadline) { status = goal >= 0 ? 0 : 2; goto done; }
        }
        if (node_limit >= 0 && s->nnodes >= node_limit) { status = goal >= 0 ? 0 : 2; goto done; }
        if (s->nnodes >= s->max_nodes) { status = goal >= 0 ? 0 : 2; s->oom = 1; goto done; }
        int32_t id = s->open[s->nopen - 1];
        HNode *h = &s->nodes[id];
        if (goal >= 0 && s->nodes[goal].g <= s->nodes[0].h) { status = 0; goto done; } /* optimal */
        if (goal >= 0 && h->g + h->h >= s->nodes[goal].g) { s->nopen--; continue; }
        if (h->lhead < 0) { s->nopen--; continue; }
        if (goal < 0 && is_goal(s, s->configs + (int64_t)id * N)) {
            goal = id;
            first_g = h->g;
            if (t_refine <= 0 || h->g <= s->nodes[0].h) { status = 0; goto done; }
            deadline = now_s() + t_refine;
            continue;
        }
        int32_t l = h->lhead;
        h->lhead = s->lnodes[l].next;
        if (h->lhead < 0) h->ltail = -1;
        if (expand_low(s, id, l)) { status = -1; goto done; }
        int ok = new_config(s, id, l);
        if (ok)
            for (int i = 0; i < N; ++i) cfg[i] = s->v_next[i];
        pibt_clear(s);
        if (!ok) continue;
        uint64_t hv = hash_config(cfg, N);
        int64_t known = table_find(s, cfg, hv);
        if (known >= 0) {
            if (add_succ(&s->nodes[id], (int32_t)known, 1) || rewrite(s, id, (int32_t)known, goal)) { status = -1; goto done; }
            int32_t ins = rndf(s) >= RESTART_RATE ? (int32_t)known : 0;
            if (goal < 0 || s->nodes[ins].g + s->nodes[ins].h < s->nodes[goal].g)
                if (push_open(s, ins)) { status = -1; goto done; }
        } else {
            int32_t nid = new_node(s, cfg, id, hv);
            if (nid < 0 || add_succ(&s->nodes[id], nid, 0)) { status = -1; goto done; }
            HNode *nn = &s->nodes[nid];
            if (goal < 0 || nn->g + nn->h < s->nodes[goal].g)
                if (push_open(s, nid)) { status = -1; goto done; }
        }
    }
    status = goal >= 0 ? 0 : 1;
done:
    free(cfg);
    *goal_out = goal;
    *refined = goal >= 0 && s->nodes[goal].g < first_g;
    return status;
}

static void free_state(S *s) {
    for (int64_t k = 0; k < s->nnodes; ++k) free(s->nodes[k].succ);
    free(s->nodes); free(s->configs); free(s->orders); free(s->prios); free(s->lnodes);
    free(s->table); free(s->open); free(s->occ_now); free(s->occ_next); free(s->v_now);
    free(s->v_next); free(s->cands); free(s->sort_tmp); free(s->tie); free(s->deg); free(s->adj); free(s->goals);
    free(s->rot_mark);
}

static int get_buf(PyObject *o, Py_buffer *b, Py_ssize_t itemsize, const char *what) {
    if (PyObject_GetBuffer(o, b, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) return -1;
    if (b->itemsize != itemsize) {
        PyErr_Format(PyExc_TypeError, "_lacam.search: %s must hold %zd-byte integers", what, itemsize);
        PyBuffer_Release(b);
        return -1;
    }
    return 0;
}

static int setup(S *s, const int64_t *nbr, const int64_t *st, const int64_t *gl) {
    int N = s->N, V = s->V;
    s->deg = calloc(V, sizeof(int32_t));
    s->adj = malloc(sizeof(int32_t) * 4 * (size_t)V);
    s->goals = malloc(sizeof(int32_t) * N);
    s->occ_now = malloc(sizeof(int32_t) * V);
    s->occ_next = malloc(sizeof(int32_t) * V);
    s->tie = calloc(V, sizeof(float));
    s->v_now = malloc(sizeof(int32_t) * N);
    s->v_next = malloc(sizeof(int32_t) * N);
    s->cands = malloc(sizeof(int32_t) * 5 * (size_t)N);
    s->sort_tmp = malloc(sizeof(int32_t) * N);
    s->rot_mark = malloc(sizeof(int32_t) * N);
    if (!s->rot_mark || !s->sort_tmp || !s->deg || !s->adj || !s->goals || !s->occ_now || !s->occ_next || !s->tie || !s->v_now || !s->v_next || !s->cands)
        return -1;
    for (int v = 0; v < V; ++v) {
        s->occ_now[v] = s->occ_next[v] = -1;
        for (int a = 1; a < 5; ++a) {
            int64_t u = nbr[(int64_t)v * 5 + a];
            if (u >= 0 && u < V && u != v) s->adj[v * 4 + s->deg[v]++] = (int32_t)u;
        }
    }
    for (int i = 0; i < N; ++i) {
        s->goals[i] = (int32_t)gl[i];
        s->v_now[i] = s->v_next[i] = -1;
    }
    int32_t *c = malloc(sizeof(int32_t) * N);
    if (!c) return -1;
    for (int i = 0; i < N; ++i) c[i] = (int32_t)st[i];
    int32_t root = new_node(s, c, -1, hash_config(c, N));
    free(c);
    if (root < 0 || push_open(s, root)) return -1;
    return 0;
}

static PyObject *plan_bytes(S *s, int32_t goal) {
    int N = s->N, T = s->nodes[goal].g;
    PyObject *out = PyBytes_FromStringAndSize(NULL, (Py_ssize_t)(T + 1) * N * 8);
    if (!out) return NULL;
    int64_t *p = (int64_t *)PyBytes_AS_STRING(out);
    int32_t id = goal;
    for (int t = T; t >= 0; --t) {
        const int32_t *c = s->configs + (int64_t)id * N;
        for (int i = 0; i < N; ++i) p[(int64_t)t * N + i] = c[i];
        id = s->nodes[id].parent;
        if (id < 0 && t > 0) { /* cannot happen: g counts parents */
            Py_DECREF(out);
            PyErr_SetString(PyExc_RuntimeError, "_lacam.search: broken parent chain");
            return NULL;
        }
    }
    return out;
}

static PyObject *search(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *onbr, *ost, *ogl, *odist;
    unsigned long long seed;
    long long node_limit, mem_limit;
    double time_limit, refine;
    int swap, rotations = 1;
    if (!PyArg_ParseTuple(args, "OOOOKLddiL|p", &onbr, &ost, &ogl, &odist, &seed, &node_limit, &time_limit, &refine,
                          &swap, &mem_limit, &rotations))
        return NULL;
    Py_buffer bn, bs, bg, bd;
    if (get_buf(onbr, &bn, 8, "nbr")) return NULL;
    if (get_buf(ost, &bs, 8, "starts")) { PyBuffer_Release(&bn); return NULL; }
    if (get_buf(ogl, &bg, 8, "goals")) { PyBuffer_Release(&bn); PyBuffer_Release(&bs); return NULL; }
    if (get_buf(odist, &bd, 4, "dist")) { PyBuffer_Release(&bn); PyBuffer_Release(&bs); PyBuffer_Release(&bg); return NULL; }
    S s;
    memset(&s, 0, sizeof(s));
    s.N = (int)(bs.len / 8);
    s.V = (int)(bn.len / 40);
    PyObject *result = NULL;
    if (bg.len != bs.len || bd.len != (Py_ssize_t)s.N * s.V * 4 || s.N == 0) {
        PyErr_SetString(PyExc_ValueError, "_lacam.search: shapes of nbr, starts, goals and dist disagree");
        goto out;
    }
    s.dist = (const int32_t *)bd.buf;
    s.swap = swap;
    s.rotations = rotations;
    s.rng = seed * 0x9E3779B97F4A7C15ULL + 0x2545F4914F6CDD1DULL;
    if (!s.rng) s.rng = 1;
    s.max_nodes = mem_limit / ((int64_t)s.N * 12 + 64);
    if (s.max_nodes < 16) s.max_nodes = 16;
    int status = 2, refined = 0;
    int32_t goal = -1;
    Py_BEGIN_ALLOW_THREADS
    if (setup(&s, (const int64_t *)bn.buf, (const int64_t *)bs.buf, (const int64_t *)bg.buf) == 0) {
        double t0 = now_s();
        status = run(&s, t0 + time_limit, refine, node_limit, &goal, &refined);
    } else status = -1;
    Py_END_ALLOW_THREADS
    if (status < 0) { PyErr_NoMemory(); goto out; }
    PyObject *plan = Py_None;
    if (status == 0) {
        plan = plan_bytes(&s, goal);
        if (!plan) goto out;
    } else Py_INCREF(plan);
    result = Py_BuildValue("iNLi", status, plan, (long long)s.nnodes, refined);
out:
    free_state(&s);
    PyBuffer_Release(&bn); PyBuffer_Release(&bs); PyBuffer_Release(&bg); PyBuffer_Release(&bd);
    return result;
}

/* ---------------------------------------------------------------- one PIBT step (llmdr.pibt.pibt_step)
 *
 * The same search as pibt.py's _Search.plan: agent k tries its candidate cells in order; a cell
 * that is blocked (-1), already taken for the next step, or held by an agent that moves into k's
 * cell (a swap) is skipped; taking a cell held by an agent not yet planned pushes that agent
 * (priority inheritance), and when the pushed agent finds no cell k tries its next candidate;
 * an agent with no candidate left stays. The scratch tables are kept between calls (under the
 * GIL) and only the touched entries are cleared.
 */

typedef struct {
    const int64_t *cur, *opt, *pin;
    int64_t *nxt;
    int32_t *occ_now, *occ_next;
    int k;
} P;

static int32_t *p_occ_now = NULL, *p_occ_next = NULL;
static int64_t p_cells = 0;

static int p_plan(P *p, int64_t a) {
    int64_t here = p->cur[a];
    const int64_t *opts = p->pin[a] >= 0 ? &p->pin[a] : p->opt + a * p->k;
    int n = p->pin[a] >= 0 ? 1 : p->k;
    for (int c = 0; c < n; ++c) {
        int64_t v = opts[c];
        if (v < 0 || p->occ_next[v] >= 0) continue;
        int64_t j = p->occ_now[v];
        if (j >= 0 && j != a && p->nxt[j] == here) continue;
        p->nxt[a] = v;
        p->occ_next[v] = (int32_t)a;
        if (j >= 0 && j != a && p->nxt[j] == -1) {
            if (p_plan(p, j)) return 1;
            continue;
        }
        return 1;
    }
    p->nxt[a] = here;
    p->occ_next[here] = (int32_t)a;
    return 0;
}

static PyObject *pibt_step_c(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *ocur, *oopt, *opin, *oord, *oset, *ofix;
    long long cells;
    int k;
    if (!PyArg_ParseTuple(args, "LOOiOOOO", &cells, &ocur, &oopt, &k, &opin, &oord, &oset, &ofix)) return NULL;
    Py_buffer bc, bo, bp, br, bs, bf;
    if (get_buf(ocur, &bc, 8, "current")) return NULL;
    if (get_buf(oopt, &bo, 8, "options")) { PyBuffer_Release(&bc); return NULL; }
    if (get_buf(opin, &bp, 8, "pinned")) { PyBuffer_Release(&bc); PyBuffer_Release(&bo); return NULL; }
    if (get_buf(oord, &br, 8, "order")) { PyBuffer_Release(&bc); PyBuffer_Release(&bo); PyBuffer_Release(&bp); return NULL; }
    if (get_buf(oset, &bs, 8, "settled")) {
        PyBuffer_Release(&bc); PyBuffer_Release(&bo); PyBuffer_Release(&bp); PyBuffer_Release(&br); return NULL;
    }
    if (get_buf(ofix, &bf, 8, "fixed order")) {
        PyBuffer_Release(&bc); PyBuffer_Release(&bo); PyBuffer_Release(&bp); PyBuffer_Release(&br); PyBuffer_Release(&bs);
        return NULL;
    }
    PyObject *out = NULL;
    int64_t n = bc.len / 8;
    if (k < 1 || bo.len != n * k * 8 || bp.len != n * 8 || cells < 1) {
        PyErr_SetString(PyExc_ValueError, "_lacam.pibt_step: shapes of current, options and pinned disagree");
        goto done;
    }
    if (cells > p_cells) {
        int32_t *a = realloc(p_occ_now, sizeof(int32_t) * cells), *b = a ? realloc(p_occ_next, sizeof(int32_t) * cells) : NULL;
        if (a) p_occ_now = a;
        if (!a || !b) { PyErr_NoMemory(); goto done; }
        p_occ_next = b;
        for (int64_t v = p_cells; v < cells; ++v) p_occ_now[v] = p_occ_next[v] = -1;
        p_cells = cells;
    }
    out = PyBytes_FromStringAndSize(NULL, (Py_ssize_t)(n * 8));
    if (!out) goto done;
    P p = {(const int64_t *)bc.buf, (const int64_t *)bo.buf, (const int64_t *)bp.buf, (int64_t *)PyBytes_AS_STRING(out),
           p_occ_now, p_occ_next, k};
    for (int64_t a = 0; a < n; ++a) {
        p.nxt[a] = -1;
        if (p.cur[a] < 0 || p.cur[a] >= cells) {
            PyErr_SetString(PyExc_ValueError, "_lacam.pibt_step: a current cell is off the map");
            Py_CLEAR(out);
            goto clear;
        }
        p_occ_now[p.cur[a]] = (int32_t)a;
    }
    const int64_t *settled = (const int64_t *)bs.buf;  /* (agent, cell) pairs */
    for (int64_t i = 0; i + 1 < bs.len / 8; i += 2) {
        p.nxt[settled[i]] = settled[i + 1];
        p_occ_next[settled[i + 1]] = (int32_t)settled[i];
    }
    int64_t failed = -1;
    const int64_t *fix = (const int64_t *)bf.buf;
    for (int64_t i = 0; i < bf.len / 8 && failed < 0; ++i) {
        int64_t a = fix[i];
        if (p.nxt[a] == -1) p_plan(&p, a);
        if (p.nxt[a] != p.pin[a]) failed = a;
    }
    const int64_t *ord = (const int64_t *)br.buf;
    for (int64_t i = 0; i < br.len / 8 && failed < 0; ++i)
        if (p.nxt[ord[i]] == -1) p_plan(&p, ord[i]);
clear:
    for (int64_t a = 0; a < n; ++a) {
        if (p.cur[a] >= 0 && p.cur[a] < cells) p_occ_now[p.cur[a]] = -1;
        if (out && p.nxt[a] >= 0 && p.nxt[a] < cells) p_occ_next[p.nxt[a]] = -1;
    }
    if (out) {
        PyObject *res = Py_BuildValue("NL", out, (long long)failed);
        out = res;
    }
done:
    PyBuffer_Release(&bc); PyBuffer_Release(&bo); PyBuffer_Release(&bp); PyBuffer_Release(&br); PyBuffer_Release(&bs);
    PyBuffer_Release(&bf);
    return out;
}

/* ---------------------------------------------------------------- BFS distance field (llmdr.distances)
 *
 * bfs_grid(blocked, width, goal, row, far): breadth-first search from flat cell `goal` over a 4-connected
 * grid given as a (height * width) uint8 mask of blocked cells, writing each reached cell's distance
 * into `row` (int32 or uint16, already filled with `far` by the caller); returns the largest distance
 * written, or `far` as soon as a distance would reach `far` (a uint16 row too narrow for the field).
 * The queue is kept between calls (under the GIL).
 */

static int32_t *q_buf = NULL;
static int64_t q_cap = 0;

static PyObject *bfs_grid_c(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *oblk, *orow;
    long long width, goal, far;
    if (!PyArg_ParseTuple(args, "OLLOL", &oblk, &width, &goal, &orow, &far)) return NULL;
    Py_buffer bb, br;
    if (get_buf(oblk, &bb, 1, "blocked")) return NULL;
    if (PyObject_GetBuffer(orow, &br, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE | PyBUF_FORMAT) < 0) {
        PyBuffer_Release(&bb); return NULL;
    }
    PyObject *out = NULL;
    int64_t V = bb.len, isz = br.itemsize, W = width;
    const uint8_t *blk = (const uint8_t *)bb.buf;
    if (V < 1 || W < 1 || V % W || br.len / isz != V || (isz != 4 && isz != 2) || goal < 0 || goal >= V) {
        PyErr_SetString(PyExc_ValueError, "_lacam.bfs_grid: the row, the mask and the goal disagree");
        goto done;
    }
    if (V > q_cap) {
        int32_t *q = realloc(q_buf, sizeof(int32_t) * V);
        if (!q) { PyErr_NoMemory(); goto done; }
        q_buf = q;
        q_cap = V;
    }
    int32_t *d32 = isz == 4 ? (int32_t *)br.buf : NULL;
    uint16_t *d16 = isz == 2 ? (uint16_t *)br.buf : NULL;
    int64_t head = 0, tail = 0, top = 0;
    if (blk[goal]) { out = PyLong_FromLongLong(0); goto done; }
    if (d32) d32[goal] = 0; else d16[goal] = 0;
    q_buf[tail++] = (int32_t)goal;
    while (head < tail) {
        int64_t u = q_buf[head++], c = u % W;
        int64_t du = d32 ? d32[u] : d16[u];
        if (du + 1 >= far) { top = far; break; }
        int64_t nb[4] = {u - W, u + W, c > 0 ? u - 1 : -1, c + 1 < W ? u + 1 : -1};
        for (int e = 0; e < 4; ++e) {
            int64_t v = nb[e];
            if (v < 0 || v >= V || blk[v]) continue;
            if ((d32 ? d32[v] : d16[v]) != far) continue;
            if (d32) d32[v] = (int32_t)(du + 1); else d16[v] = (uint16_t)(du + 1);
            top = du + 1;
            q_buf[tail++] = (int32_t)v;
        }
    }
    out = PyLong_FromLongLong(top);
done:
    PyBuffer_Release(&bb); PyBuffer_Release(&br);
    return out;
}

/* ---------------------------------------------------------------- local joint search (llmdr.joint._search)
 *
 * joint_search(table, dist, start, parent, max_depth, patience, budget[, ranks]): the breadth-first search of
 * joint.py's _search over the joint states of n = 2 or 3 agents in a region of M cells (a state is the
 * sum of agent i's local cell times M ** i), with the same early stops (an empty level, the floor, the
 * patience, the budget of reached states, max_depth).
 *   table  : (M * 5) int64 local neighbour of each region cell per action, -1 outside the region
 *   dist   : (n * M) int64 each agent's distance to its goal from each region cell
 *   start  : the start state; parent : (M ** n) int64, filled with -1 by the caller, written here
 * Successors come in _successors' order (frontier states ascending, then the joint actions with the first
 * agent's action slowest; no shared cell, no swap; with ranks, an (n) int64 of the agents' indices in the
 * environment, no agent entering the cell of one with a higher index that leaves it in the same step,
 * POGEMA's priority rule); a state reached twice in one level keeps the last
 * parent written, as NumPy's fancy assignment does, and each level's frontier is its new states
 * ascending. Returns (ties, best): the number of lowest-cost states of each level that improved on the
 * best cost so far, in level order, and a bytes object of int64 holding the lowest-cost states
 * (ascending) of the last such level, so that Python makes _pick_best's draws itself, in the same order.
 * The states reached so far and those new in the current level are bitmaps (a few KiB: they stay in
 * cache); a level's new states are read off its bitmap in ascending order.
 */

typedef struct {
    int n;
    int64_t m, nstates, words;
    const int64_t *dist;
    int32_t *moves, *deg;  /* each cell's legal local moves in action order, and how many */
    int64_t *parent, *front, *fresh, *cost, *ties, *counts;
    uint64_t *seen, *now;  /* reached at an earlier level / new in this level */
    int64_t nfront, nfresh, nties, ncounts;
    int ordered;           /* POGEMA's rule: follow only a lower-indexed agent */
    int64_t rank[3];       /* each agent's index in the environment (ordered only) */
} J;

static int64_t j_cost(const J *j, int64_t s) {
    int64_t c = 0;
    for (int i = 0; i < j->n; ++i, s /= j->m) c += j->dist[i * j->m + s % j->m];
    return c;
}

static inline void j_visit(J *j, int64_t src, int64_t child) {
    uint64_t bit = 1ULL << (child & 63);
    if (j->seen[child >> 6] & bit) return;  /* reached at an earlier level */
    j->now[child >> 6] |= bit;
    j->parent[child] = src;  /* the last pair written wins */
}

/* Whether agent i may move from here_i to c when agent k moves from here_k to moved_k: no shared cell, no
 * swap, and with ordered, no agent following (entering the cell another leaves) one of a higher rank. */
static inline int j_legal(const J *j, int i, int k, int64_t c, int64_t here_i, int64_t moved_k, int64_t here_k) {
    if (c == moved_k || (c == here_k && moved_k == here_i)) return 0;
    if (!j->ordered) return 1;
    if (j->rank[k] > j->rank[i] && c == here_k && moved_k != here_k) return 0;  /* i follows k */
    if (j->rank[i] > j->rank[k] && moved_k == here_i && c != here_i) return 0;  /* k follows i */
    return 1;
}

static void j_expand2(J *j, int64_t s) {
    int64_t m = j->m, h0 = s % m, h1 = s / m;
    const int32_t *m0 = j->moves + h0 * 5, *m1 = j->moves + h1 * 5;
    for (int a = 0; a < j->deg[h0]; ++a)
        for (int b = 0; b < j->deg[h1]; ++b)
            if (j_legal(j, 1, 0, m1[b], h1, m0[a], h0)) j_visit(j, s, m0[a] + m1[b] * m);
}

static void j_expand3(J *j, int64_t s) {
    int64_t m = j->m, h0 = s % m, h1 = (s / m) % m, h2 = s / (m * m);
    const int32_t *m0 = j->moves + h0 * 5, *m1 = j->moves + h1 * 5, *m2 = j->moves + h2 * 5;
    for (int a = 0; a < j->deg[h0]; ++a) {
        int64_t c0 = m0[a];
        for (int b = 0; b < j->deg[h1]; ++b) {
            int64_t c1 = m1[b];
            if (!j_legal(j, 1, 0, c1, h1, c0, h0)) continue;
            for (int c = 0; c < j->deg[h2]; ++c) {
                int64_t c2 = m2[c];
                if (j_legal(j, 2, 0, c2, h2, c0, h0) && j_legal(j, 2, 1, c2, h2, c1, h1)) j_visit(j, s, c0 + (c1 + c2 * m) * m);
            }
        }
    }
}

static inline int j_low_bit(uint64_t x) { /* the index of the lowest set bit of x != 0 */
#if defined(__GNUC__) || defined(__clang__)
    return __builtin_ctzll(x);
#else
    int b = 0;
    while (!(x >> b & 1)) ++b;
    return b;
#endif
}

/* The new states of this level, ascending, off the bitmap (which then joins the reached states). */
static void j_collect(J *j) {
    j->nfresh = 0;
    for (int64_t w = 0; w < j->words; ++w) {
        uint64_t bits = j->now[w];
        if (!bits) continue;
        j->seen[w] |= bits;
        j->now[w] = 0;
        for (; bits; bits &= bits - 1) j->fresh[j->nfresh++] = w * 64 + j_low_bit(bits);
    }
}

/* One level: the new states of the frontier's successors, ascending; their lowest cost. */
static int64_t j_level(J *j) {
    for (int64_t f = 0; f < j->nfront; ++f) {
        if (j->n == 2) j_expand2(j, j->front[f]);
        else j_expand3(j, j->front[f]);
    }
    j_collect(j);
    int64_t lo = INT64_MAX;
    for (int64_t k = 0; k < j->nfresh; ++k) {
        j->cost[k] = j_cost(j, j->fresh[k]);
        if (j->cost[k] < lo) lo = j->cost[k];
    }
    return lo;
}

static void j_keep_ties(J *j, int64_t lo) {
    j->nties = 0;
    for (int64_t k = 0; k < j->nfresh; ++k)
        if (j->cost[k] == lo) j->ties[j->nties++] = j->fresh[k];
    j->counts[j->ncounts++] = j->nties;
}

static int64_t j_floor(const J *j) {
    int64_t floor = 0;
    for (int i = 0; i < j->n; ++i) {
        int64_t lo = INT64_MAX;
        for (int64_t c = 0; c < j->m; ++c) lo = j->dist[i * j->m + c] < lo ? j->dist[i * j->m + c] : lo;
        floor += lo;
    }
    return floor;
}

static void j_run(J *j, int64_t start, int64_t max_depth, int64_t patience, int64_t budget) {
    int64_t floor = j_floor(j), reached = 1, since = 0, best = j_cost(j, start);
    j->parent[start] = start;
    j->seen[start >> 6] |= 1ULL << (start & 63);
    j->front[0] = start;
    j->nfront = 1;
    for (int64_t lv = 1; lv <= max_depth; ++lv) {
        int64_t lo = j_level(j);
        if (j->nfresh == 0) break;
        since += 1;
        if (lo < best) {
            j_keep_ties(j, lo);
            best = lo;
            since = 0;
            if (best <= floor) break;
        }
        reached += j->nfresh;
        if (since > patience || reached >= budget) break;
        int64_t *t = j->front;
        j->front = j->fresh;
        j->fresh = t;
        j->nfront = j->nfresh;
    }
}

/* The shapes agree, n is 2 or 3, the table stays inside the region and the start is a state: 0, else -1
 * with an error set. */
static int j_check(J *j, const int64_t *table, Py_ssize_t table_len, Py_ssize_t dist_len, Py_ssize_t parent_len,
                   int64_t start) {
    j->m = (int64_t)(table_len / 40);
    j->n = j->m > 0 ? (int)(dist_len / 8 / j->m) : 0;
    if (j->m < 1 || table_len != j->m * 40 || dist_len != (Py_ssize_t)j->n * j->m * 8 || j->n < 2 || j->n > 3) {
        PyErr_SetString(PyExc_ValueError, "_lacam.joint_search: shapes of table and dist disagree (2 or 3 agents)");
        return -1;
    }
    if (j->m > (j->n == 2 ? 46340 : 1290)) {
        PyErr_SetString(PyExc_ValueError, "_lacam.joint_search: the joint state space is too large");
        return -1;
    }
    j->nstates = j->n == 2 ? j->m * j->m : j->m * j->m * j->m;
    if (parent_len != j->nstates * 8 || start < 0 || start >= j->nstates) {
        PyErr_SetString(PyExc_ValueError, "_lacam.joint_search: parent must hold M ** n states and start be one");
        return -1;
    }
    for (int64_t k = 0; k < j->m * 5; ++k)
        if (table[k] < -1 || table[k] >= j->m) {
            PyErr_SetString(PyExc_ValueError, "_lacam.joint_search: a table entry is outside the region");
            return -1;
        }
    return 0;
}

static int j_alloc(J *j, const int64_t *table, int64_t max_depth) {
    size_t ns = (size_t)j->nstates, nc = (size_t)(max_depth < j->nstates ? (max_depth > 0 ? max_depth : 1) : j->nstates);
    j->words = (j->nstates + 63) / 64;
    j->moves = malloc(sizeof(int32_t) * 5 * (size_t)j->m);
    j->deg = calloc((size_t)j->m, sizeof(int32_t));
    j->seen = calloc((size_t)j->words, sizeof(uint64_t));
    j->now = calloc((size_t)j->words, sizeof(uint64_t));
    j->front = malloc(sizeof(int64_t) * ns);
    j->fresh = malloc(sizeof(int64_t) * ns);
    j->cost = malloc(sizeof(int64_t) * ns);
    j->ties = malloc(sizeof(int64_t) * ns);
    j->counts = malloc(sizeof(int64_t) * nc);
    if (!j->moves || !j->deg || !j->seen || !j->now || !j->front || !j->fresh || !j->cost || !j->ties || !j->counts)
        return -1;
    for (int64_t c = 0; c < j->m; ++c)
        for (int a = 0; a < 5; ++a)
            if (table[c * 5 + a] >= 0) j->moves[c * 5 + j->deg[c]++] = (int32_t)table[c * 5 + a];
    return 0;
}

static void j_free(J *j) {
    free(j->moves); free(j->deg); free(j->seen); free(j->now);
    free(j->front); free(j->fresh); free(j->cost); free(j->ties); free(j->counts);
}

static PyObject *j_result(const J *j) {
    PyObject *counts = PyList_New((Py_ssize_t)j->ncounts);
    if (!counts) return NULL;
    for (int64_t k = 0; k < j->ncounts; ++k) {
        PyObject *c = PyLong_FromLongLong(j->counts[k]);
        if (!c) { Py_DECREF(counts); return NULL; }
        PyList_SET_ITEM(counts, (Py_ssize_t)k, c);
    }
    PyObject *ties = PyBytes_FromStringAndSize((const char *)j->ties, (Py_ssize_t)(j->nties * 8));
    if (!ties) { Py_DECREF(counts); return NULL; }
    return Py_BuildValue("NN", counts, ties);
}

static PyObject *joint_search_c(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *otab, *odist, *opar, *oranks = Py_None;
    long long start, max_depth, patience, budget;
    if (!PyArg_ParseTuple(args, "OOLOLLL|O", &otab, &odist, &start, &opar, &max_depth, &patience, &budget, &oranks))
        return NULL;
    Py_buffer bt, bd, bp;
    if (get_buf(otab, &bt, 8, "table")) return NULL;
    if (get_buf(odist, &bd, 8, "dist")) { PyBuffer_Release(&bt); return NULL; }
    if (PyObject_GetBuffer(opar, &bp, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE | PyBUF_FORMAT) < 0) {
        PyBuffer_Release(&bt); PyBuffer_Release(&bd); return NULL;
    }
    J j;
    memset(&j, 0, sizeof(j));
    j.dist = (const int64_t *)bd.buf;
    j.parent = (int64_t *)bp.buf;
    PyObject *out = NULL;
    int ranks_ok = 1;
    if (oranks != Py_None) {
        Py_buffer br;
        if (get_buf(oranks, &br, 8, "ranks")) ranks_ok = 0;
        else {
            Py_ssize_t nr = br.len / 8;
            for (Py_ssize_t k = 0; k < nr && k < 3; ++k) j.rank[k] = ((const int64_t *)br.buf)[k];
            j.ordered = 1;
            if (nr != (Py_ssize_t)(bd.len / 8 / (bt.len / 40 > 0 ? bt.len / 40 : 1))) {
                PyErr_SetString(PyExc_ValueError, "_lacam.joint_search: ranks must hold one index per agent");
                ranks_ok = 0;
            }
            PyBuffer_Release(&br);
        }
    }
    if (ranks_ok && bp.itemsize != 8) PyErr_SetString(PyExc_TypeError, "_lacam.joint_search: parent must hold 8-byte integers");
    else if (ranks_ok && j_check(&j, (const int64_t *)bt.buf, bt.len, bd.len, bp.len, start) == 0) {
        if (j_alloc(&j, (const int64_t *)bt.buf, max_depth)) PyErr_NoMemory();
        else {
            Py_BEGIN_ALLOW_THREADS
            j_run(&j, start, max_depth, patience, budget);
            Py_END_ALLOW_THREADS
            out = j_result(&j);
        }
    }
    j_free(&j);
    PyBuffer_Release(&bt); PyBuffer_Release(&bd); PyBuffer_Release(&bp);
    return out;
}

/* ---------------------------------------------------------------- observation windows (llmdr.observations)
 *
 * observe(obstacles, fields, unreachable, radius, plan, positions, goal_flat, priorities, visible, occupied, out):
 * every agent's (C, S, S) window of ObservationBuilder.observe (S = 2 r + 1), float32, bit for bit the
 * NumPy path's values. The obstacle and occupancy maps are padded by r on each side (Wp = W + 2 r wide):
 *   obstacles : (Hp * Wp) float32 padded obstacles
 *   fields    : (N * H * W) uint16 or int32, each agent's BFS distance to its goal as a DistanceTable stores
 *               it; a value >= unreachable: blocked or unreachable
 *   plan      : (C * 2) int64 per output channel (kind, direction: 0..3 up, down, left, right for a heuristic)
 *   positions : (N * 2) int64 cells (row, col) on the map; goal_flat : (N) int64 padded flat goals
 *   priorities: (N) float32 or None (needed by the priority channel); visible : (N) bool or None (all)
 *   occupied  : (Hp * Wp) int32 scratch, zero on entry and on return
 *   out       : (N * C * S * S) float32, written
 * Heuristic bit of a cell: 1 where it is reachable and the move's neighbour on the map has a smaller distance;
 * distance: (d - d(centre)) / (2 r) clipped to [-1, 1] with d = min(field, 29999), 1 where the cell is
 * outside, blocked or unreachable. The visible agents are scattered into occupied (1 + index; the last agent
 * on a cell wins, as NumPy's fancy assignment does), each window is read off it, and the cells are cleared.
 */

enum { OB_AGENTS, OB_OBSTACLES, OB_HEURISTIC, OB_DISTANCE, OB_AT_GOAL, OB_PRIORITY, OB_KINDS };

#define OB_FAR 30000
#define OB_OFF INT32_MAX  /* a patch cell off the map */
#define OB_UNR (INT32_MAX - 1)  /* a patch cell whose field value is unreachable (blocked cells are, in BFS fields) */

static uint64_t row_hash(const unsigned char *p, size_t len);  /* the window memo's hash, below */
static Py_ssize_t memo_probe(const int64_t *table, const uint64_t *keys, Py_ssize_t mask, const unsigned char *store,
                             Py_ssize_t row, Py_ssize_t cap, const unsigned char *key, uint64_t h);

/* A memo index as observe reads it (see llmdr.learned.window_memo): keys of row bytes in a ring store, a
 * power-of-two hash table over them, their outputs. */
typedef struct {
    const unsigned char *store;
    Py_ssize_t row, cap, mask;
    const uint64_t *keys;
    const int64_t *table;
    const double *outs;
} OIndex;

/* observe's optional memos: agents are looked up by what their window is made of (known), then the windows
 * built for the others by their bytes (seen); only windows found in neither are left to evaluate. */
typedef struct {
    OIndex known, seen;
    int has_seen;
    Py_ssize_t width;
    double *raw;                 /* (N, width) the found agents' outputs, written */
    int64_t *kmiss, *wmiss;      /* (N) the agents not known, the agents whose window was not seen either, in order */
    unsigned char *kfresh;       /* (N, known.row) the keys of the agents not known */
    uint64_t *khash, *whash;     /* (N) their hashes, and those of the windows not seen */
    int32_t *key;                /* (known.row / 4) scratch */
    Py_ssize_t kd, kw;           /* agents not known, windows not seen, so far */
} OM;

typedef struct {
    int64_t n, c, s, r, hp, wp, h, w, unreach;
    Py_ssize_t fsize;  /* 2: uint16 fields, 4: int32 */
    const float *obst, *prio;
    float *at_goal;   /* (N) 1 where agent b stands on its goal (filled by ob_run) */
    int32_t *patch;   /* (S + 2)^2 the agent's distances around its window (filled by ob_window) */
    int dynamic;      /* any of agents, at_goal, priority in the plan */
    const void *fields;
    const int64_t *plan, *pos, *goal;
    const uint8_t *vis;
    int32_t *occ;
    float *out;
    OM *memo;         /* NULL: every window is built */
    int has_prio, has_at_goal;
} O;

static inline int64_t ob_cell(const O *o, int64_t a) { /* padded flat cell of agent a's centre */
    return (o->pos[2 * a] + o->r) * o->wp + o->pos[2 * a + 1] + o->r;
}

static inline float ob_sign(float x) { return x > 0 ? 1.0f : x < 0 ? -1.0f : x == 0 ? 0.0f : x; } /* np.sign */

/* One window of the padded float map whose top-left corner is padded cell p0. */
static void ob_copy(const O *o, const float *src, int64_t p0, float *w) {
    for (int64_t i = 0; i < o->s; ++i) memcpy(w + i * o->s, src + p0 + i * o->wp, sizeof(float) * o->s);
}

/* Agent a's distances on the (S + 2) x (S + 2) cells around its window: OB_OFF off the map, OB_UNR where
 * the field holds unreachable (so the order of values is the field's own). */
#define OB_PATCH_ROW(T)                                                                                  \
    do {                                                                                                 \
        const T *src = (const T *)o->fields + a * plane + y * o->w;                                     \
        if (x0 >= 0 && x0 + t <= o->w)                                                                  \
            for (int64_t j = 0; j < t; ++j) { int64_t v = src[x0 + j]; row[j] = v >= o->unreach ? OB_UNR : (int32_t)v; } \
        else                                                                                             \
            for (int64_t j = 0, x = x0; j < t; ++j, ++x) {                                              \
                int64_t v = x < 0 || x >= o->w ? -1 : (int64_t)src[x];                                  \
                row[j] = v < 0 ? OB_OFF : v >= o->unreach ? OB_UNR : (int32_t)v;                        \
            }                                                                                            \
    } while (0)

static void ob_fill_patch(const O *o, int64_t a) {
    int64_t t = o->s + 2, y0 = o->pos[2 * a] - o->r - 1, x0 = o->pos[2 * a + 1] - o->r - 1, plane = o->h * o->w;
    for (int64_t i = 0; i < t; ++i) {
        int64_t y = y0 + i;
        int32_t *row = o->patch + i * t;
        if (y < 0 || y >= o->h) { for (int64_t j = 0; j < t; ++j) row[j] = OB_OFF; continue; }
        if (o->fsize == 2) OB_PATCH_ROW(uint16_t);
        else OB_PATCH_ROW(int32_t);
    }
}

static inline int32_t ob_clipped(int32_t d) { return d >= OB_UNR ? OB_FAR : d < OB_FAR - 1 ? d : OB_FAR - 1; }

/* The heuristic bits (hw[dir]: up, down, left, right, NULL where not observed) and the distance channel (dw,
 * or NULL) of the window whose top-left padded cell is p0, in one pass over the patch. Heuristic: 1 where the
 * cell is on the map and free and the move's neighbour on the map has a smaller field value; distance:
 * (d - d(centre)) / (2 r) clipped to [-1, 1], 1 where d is far (off the map or unreachable). */
static void ob_static(const O *o, int64_t p0, float *const hw[4], float *dw) {
    int64_t t = o->s + 2;
    float centre = (float)ob_clipped(o->patch[(o->r + 1) * t + o->r + 1]), scale = (float)(2 * o->r);
    for (int64_t i = 0; i < o->s; ++i) {
        const int32_t *c = o->patch + (i + 1) * t + 1;
        const float *blocked = o->obst + p0 + i * o->wp;
        int64_t base = i * o->s;
        for (int64_t j = 0; j < o->s; ++j) {
            int32_t d = c[j];
            int on = d != OB_OFF && blocked[j] == 0.0f;
            if (hw[0]) hw[0][base + j] = on && c[j - t] < d ? 1.0f : 0.0f;
            if (hw[1]) hw[1][base + j] = on && c[j + t] < d ? 1.0f : 0.0f;
            if (hw[2]) hw[2][base + j] = on && c[j - 1] < d ? 1.0f : 0.0f;
            if (hw[3]) hw[3][base + j] = on && c[j + 1] < d ? 1.0f : 0.0f;
            if (dw) {
                int32_t v = ob_clipped(d);
                float rel = ((float)v - centre) / scale;
                rel = rel < -1.0f ? -1.0f : rel > 1.0f ? 1.0f : rel;
                dw[base + j] = v >= OB_FAR ? 1.0f : rel;
            }
        }
    }
}

/* agents (kind OB_AGENTS), at_goal or priority of agent a's window: the value of a cell without agents
 * everywhere, then the nocc occupied cells at[] (window index) with their agents who[]. The centre is
 * never an "other" agent, but its occupant's priority still signs its zero (NumPy's sign(...) * 0). */
static void ob_dynamic(const O *o, int64_t kind, int64_t a, const int32_t *at, const int32_t *who, int64_t nocc,
                       float *w) {
    int64_t area = o->s * o->s, centre = o->r * o->s + o->r;
    float own = kind == OB_PRIORITY ? o->prio[a] : 0.0f;
    float empty = kind == OB_PRIORITY ? ob_sign(0.0f - own) * 0.0f : 0.0f;
    for (int64_t i = 0; i < area; ++i) w[i] = empty;
    for (int64_t q = 0; q < nocc; ++q) {
        int32_t b = who[q];
        float v = kind == OB_AGENTS ? 1.0f : kind == OB_AT_GOAL ? o->at_goal[b] : ob_sign(o->prio[b] - own);
        w[at[q]] = at[q] == centre ? v * 0.0f : v;  /* at_goal: (0 or 1) * 1 */
    }
    if (kind != OB_PRIORITY) w[centre] = 0.0f;
}

static inline int32_t ob_sign_class(float v) { return v > 0 ? 1 : v < 0 ? 2 : v == 0 ? 0 : 3; }

static inline Py_ssize_t ob_probe(const OIndex *x, const unsigned char *key, uint64_t h) {
    return x->cap ? memo_probe(x->table, x->keys, x->mask, x->store, x->row, x->cap, key, h) : -1;
}

/* With memos: agent a's key (its index, its cell, the sign of its priority and, per agent drawn in its window,
 * the window cell, whether that agent is on its goal and the sign of the priority difference: everything its
 * window is made of in this episode) is looked up; a known key gives its output and no window. Returns where
 * the window goes (NULL: known). */
static float *ob_known(const O *o, int64_t a, const int32_t *at, const int32_t *who, int64_t nocc) {
    OM *m = o->memo;
    float *dst = o->out + a * o->c * o->s * o->s;
    if (!m) return dst;
    int32_t *key = m->key;
    Py_ssize_t row = m->known.row;
    memset(key, 0, (size_t)row);
    float own = o->has_prio ? o->prio[a] : 0.0f;
    key[0] = (int32_t)a;
    key[1] = (int32_t)(o->pos[2 * a] * o->w + o->pos[2 * a + 1]);
    key[2] = o->has_prio ? ob_sign_class(own) : 0;
    key[3] = (int32_t)nocc;
    for (int64_t q = 0; q < nocc; ++q) {
        int32_t b = who[q];
        int32_t cls = o->has_prio ? ob_sign_class(ob_sign(o->prio[b] - own)) : 0;
        int32_t goal = o->has_at_goal && o->at_goal[b] != 0.0f;
        key[4 + q] = at[q] * 16 + goal * 4 + cls;
    }
    uint64_t h = row_hash((const unsigned char *)key, (size_t)row);
    Py_ssize_t slot = ob_probe(&m->known, (const unsigned char *)key, h);
    if (slot >= 0) {
        memcpy(m->raw + a * m->width, m->known.outs + slot * m->width, sizeof(double) * (size_t)m->width);
        return NULL;
    }
    memcpy(m->kfresh + m->kd * row, key, (size_t)row);
    m->khash[m->kd] = h;
    m->kmiss[m->kd++] = a;
    return o->out + m->kw * o->c * o->s * o->s;  /* the windows to evaluate, packed in order */
}

/* With memos: agent a's window, just built at dst, looked up by its bytes; not seen: it stays packed for evaluation. */
static void ob_seen(const O *o, int64_t a, const float *dst) {
    OM *m = o->memo;
    if (!m) return;
    size_t bytes = sizeof(float) * (size_t)(o->c * o->s * o->s);
    uint64_t h = row_hash((const unsigned char *)dst, bytes);
    Py_ssize_t slot = m->has_seen ? ob_probe(&m->seen, (const unsigned char *)dst, h) : -1;
    if (slot >= 0) {
        memcpy(m->raw + a * m->width, m->seen.outs + slot * m->width, sizeof(double) * (size_t)m->width);
        return;
    }
    m->whash[m->kw] = h;
    m->wmiss[m->kw++] = a;
}

static void ob_window(const O *o, int64_t a, int32_t *at, int32_t *who) {
    int64_t p0 = o->pos[2 * a] * o->wp + o->pos[2 * a + 1], area = o->s * o->s, nocc = 0;
    float *hw[4] = {NULL, NULL, NULL, NULL}, *dw = NULL;
    for (int64_t i = 0; (o->dynamic || o->memo) && i < o->s; ++i)
        for (int64_t j = 0; j < o->s; ++j) {
            int32_t b = o->occ[p0 + i * o->wp + j] - 1;
            if (b < 0) continue;
            at[nocc] = (int32_t)(i * o->s + j);
            who[nocc++] = b;
        }
    float *dst = ob_known(o, a, at, who, nocc);
    if (!dst) return;
    for (int64_t ch = 0; ch < o->c; ++ch) {
        int64_t kind = o->plan[2 * ch];
        float *w = dst + ch * area;
        if (kind == OB_OBSTACLES) ob_copy(o, o->obst, p0, w);
        else if (kind == OB_HEURISTIC) hw[o->plan[2 * ch + 1]] = w;
        else if (kind == OB_DISTANCE) dw = w;
        else ob_dynamic(o, kind, a, at, who, nocc, w);
    }
    if (hw[0] || hw[1] || hw[2] || hw[3] || dw) {
        ob_fill_patch(o, a);
        ob_static(o, p0, hw, dw);
    }
    ob_seen(o, a, dst);
}

/* NULL when the sizes, the plan and the positions agree, else the complaint. */
static const char *ob_check(const O *o, Py_ssize_t obst_len, Py_ssize_t fields_len, Py_ssize_t pos_len,
                            Py_ssize_t goal_len, Py_ssize_t occ_len, Py_ssize_t out_len) {
    int64_t plane = o->hp * o->wp;
    if (o->r < 1 || o->wp <= 2 * o->r || obst_len % o->wp || o->h < 1 || occ_len != plane) return "the padded maps disagree";
    if (o->fsize != 2 && o->fsize != 4) return "the fields must be uint16 or int32";
    if (pos_len != 2 * o->n || goal_len != o->n || out_len != o->n * o->c * o->s * o->s || fields_len != o->n * o->h * o->w)
        return "the positions, goals, fields and output disagree";
    for (int64_t ch = 0; ch < o->c; ++ch) {
        int64_t kind = o->plan[2 * ch], idx = o->plan[2 * ch + 1];
        if (kind < 0 || kind >= OB_KINDS || (kind == OB_HEURISTIC && (idx < 0 || idx > 3))) return "bad channel plan";
        if (kind == OB_PRIORITY && !o->prio) return "the 'priority' channel needs priorities";
    }
    for (int64_t a = 0; a < o->n; ++a)
        if (o->pos[2 * a] < 0 || o->pos[2 * a] >= o->h || o->pos[2 * a + 1] < 0 || o->pos[2 * a + 1] >= o->w)
            return "a position lies outside the map";
    return NULL;
}

/* Scatter the visible agents, fill every window, clear the cells again; -1 when out of memory. */
static int ob_run(O *o) {
    float *at_goal = malloc(sizeof(float) * (size_t)(o->n ? o->n : 1));
    int32_t *who = malloc(sizeof(int32_t) * (size_t)(2 * o->s * o->s + (o->s + 2) * (o->s + 2)));
    if (!at_goal || !who) { free(at_goal); free(who); return -1; }
    o->at_goal = at_goal;
    o->patch = who + 2 * o->s * o->s;
    for (int64_t ch = 0; ch < o->c; ++ch) {
        int64_t kind = o->plan[2 * ch];
        o->dynamic |= kind == OB_AGENTS || kind == OB_AT_GOAL || kind == OB_PRIORITY;
        o->has_prio |= kind == OB_PRIORITY;
        o->has_at_goal |= kind == OB_AT_GOAL;
    }
    for (int64_t a = 0; a < o->n; ++a) {
        at_goal[a] = ob_cell(o, a) == o->goal[a] ? 1.0f : 0.0f;
        if (!o->vis || o->vis[a]) o->occ[ob_cell(o, a)] = (int32_t)(a + 1);
    }
    for (int64_t a = 0; a < o->n; ++a) ob_window(o, a, who, who + o->s * o->s);
    for (int64_t a = 0; a < o->n; ++a) o->occ[ob_cell(o, a)] = 0;
    free(at_goal); free(who);
    return 0;
}

/* An optional buffer: None gives NULL with b->obj == NULL. */
static int get_opt_buf(PyObject *ob, Py_buffer *b, Py_ssize_t itemsize, Py_ssize_t n, const char *what) {
    b->obj = NULL;
    b->buf = NULL;
    if (ob == Py_None) return 0;
    if (PyObject_GetBuffer(ob, b, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) return -1;
    if (b->itemsize != itemsize || b->len != n * itemsize) {
        PyErr_Format(PyExc_ValueError, "_lacam.observe: %s must hold %zd items of %zd bytes", what, n, itemsize);
        PyBuffer_Release(b);
        b->obj = NULL;
        return -1;
    }
    return 0;
}

static void release_all(Py_buffer *bufs, int count) {
    for (int i = 0; i < count; ++i)
        if (bufs[i].obj) PyBuffer_Release(&bufs[i]);
}

/* One memo index from a (store, keys, table, outputs) tuple, checked (rows of row bytes if row > 0). */
static const char *ob_index(PyObject *t, Py_buffer *b, Py_ssize_t row, Py_ssize_t width, OIndex *x) {
    PyObject *items[4];
    if (!PyArg_ParseTuple(t, "OOOO", &items[0], &items[1], &items[2], &items[3])) return "";
    for (int i = 0; i < 4; ++i)
        if (PyObject_GetBuffer(items[i], &b[i], PyBUF_C_CONTIGUOUS) < 0) return "";
    Py_ssize_t tsize = b[2].len / 8;
    x->row = row;
    x->cap = row ? b[0].len / row : 0;
    x->mask = tsize - 1;
    x->store = b[0].buf; x->keys = b[1].buf; x->table = b[2].buf; x->outs = b[3].buf;
    if (!row || b[0].len % row || b[1].len != b[2].len || tsize < 1 || (tsize & (tsize - 1)) || tsize < 2 * x->cap
        || b[3].len != 8 * width * x->cap)
        return "a memo's store, keys, table and outputs disagree";
    return NULL;
}

static PyObject *observe_c(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *oo, *of, *op, *opos, *og, *opr, *ovis, *oocc, *oout, *oknown = NULL, *oseen = NULL, *obufs = NULL;
    long long unreach, width, r;
    if (!PyArg_ParseTuple(args, "OOLLLOOOOOOO|OOO", &oo, &of, &unreach, &width, &r, &op, &opos, &og, &opr, &ovis,
                          &oocc, &oout, &oknown, &oseen, &obufs))
        return NULL;
    int with_memo = oknown != NULL && oknown != Py_None;
    if (with_memo && (oseen == NULL || obufs == NULL)) {
        PyErr_SetString(PyExc_TypeError, "_lacam.observe: a known index needs a seen index (or None) and the buffers");
        return NULL;
    }
    Py_buffer b[24];
    memset(b, 0, sizeof(b));
    PyObject *in[4] = {oo, op, opos, og};
    Py_ssize_t sizes[4] = {4, 8, 8, 8};
    const char *names[4] = {"obstacles", "plan", "positions", "goal_flat"};
    int slot[4] = {0, 2, 3, 4};
    for (int i = 0; i < 4; ++i)
        if (get_buf(in[i], &b[slot[i]], sizes[i], names[i])) { release_all(b, 24); return NULL; }
    if (PyObject_GetBuffer(of, &b[1], PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) { release_all(b, 24); return NULL; }
    O o = {.n = b[4].len / 8, .c = b[2].len / 16, .r = r, .s = 2 * r + 1, .w = width > 0 ? width : 1,
           .unreach = unreach, .fsize = b[1].itemsize};
    o.wp = o.w + 2 * o.r;
    o.hp = b[0].len / 4 / (o.wp > 0 ? o.wp : 1);
    o.h = o.hp - 2 * o.r;
    if (get_opt_buf(opr, &b[5], 4, o.n, "priorities") || get_opt_buf(ovis, &b[6], 1, o.n, "visible") ||
        PyObject_GetBuffer(oocc, &b[7], PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE | PyBUF_FORMAT) < 0 ||
        PyObject_GetBuffer(oout, &b[8], PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE | PyBUF_FORMAT) < 0) {
        release_all(b, 24); return NULL;
    }
    o.obst = b[0].buf; o.fields = b[1].buf; o.plan = b[2].buf; o.pos = b[3].buf; o.goal = b[4].buf;
    o.prio = b[5].buf; o.vis = b[6].buf; o.occ = b[7].buf; o.out = b[8].buf;
    const char *bad = (b[7].itemsize != 4 || b[8].itemsize != 4) ? "occupied and out must hold 4-byte items"
        : (o.wp < 1 || o.r < 1) ? "the padded maps disagree"
        : ob_check(&o, b[0].len / 4, b[1].len / (b[1].itemsize ? b[1].itemsize : 1), b[3].len / 8, b[4].len / 8,
                   b[7].len / 4, b[8].len / 4);
    OM m;
    memset(&m, 0, sizeof(m));
    int32_t *key = NULL;
    if (!bad && with_memo) {
        /* buffers: raw (N, width) float64, kmiss, wmiss (N) int64, kfresh (N, known row) uint8, khash, whash (N) uint64 */
        PyObject *bb[6];
        if (!PyArg_ParseTuple(obufs, "OOOOOO", &bb[0], &bb[1], &bb[2], &bb[3], &bb[4], &bb[5])) { release_all(b, 24); return NULL; }
        for (int i = 0; i < 6; ++i)
            if (PyObject_GetBuffer(bb[i], &b[9 + i], PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE) < 0) { release_all(b, 24); return NULL; }
        Py_ssize_t krow = 4 * (4 + o.s * o.s);
        m.width = o.n ? b[9].len / 8 / o.n : 1;
        m.raw = b[9].buf; m.kmiss = b[10].buf; m.wmiss = b[11].buf; m.kfresh = b[12].buf; m.khash = b[13].buf; m.whash = b[14].buf;
        if (m.width < 1 || b[9].len != 8 * m.width * o.n || b[10].len != 8 * o.n || b[11].len != 8 * o.n
            || b[12].len != krow * o.n || b[13].len != 8 * o.n || b[14].len != 8 * o.n)
            bad = "the memo's buffers disagree with the team";
        if (!bad) bad = ob_index(oknown, b + 15, krow, m.width, &m.known);
        m.has_seen = oseen != Py_None;
        if (!bad && m.has_seen) bad = ob_index(oseen, b + 19, 4 * o.c * o.s * o.s, m.width, &m.seen);
        if (bad && !*bad) { release_all(b, 24); return NULL; }  /* a Python error is set */
        if (!bad && !(key = malloc((size_t)krow))) { release_all(b, 24); return PyErr_NoMemory(); }
        m.key = key;
        o.memo = &m;
    }
    int failed = bad != NULL;
    if (bad) PyErr_Format(PyExc_ValueError, "_lacam.observe: %s", bad);
    else if (ob_run(&o)) { PyErr_NoMemory(); failed = 1; }
    free(key);
    release_all(b, 24);
    if (failed) return NULL;
    if (with_memo) return Py_BuildValue("nn", m.kd, m.kw);
    Py_RETURN_NONE;
}

/* ---------------------------------------------------------------- the lead's cost field (llmdr.strategies)
 *
 * cost_field(table, step_cost, goal, limit, out[, anchor, width, slack]): CellGraph.distances, a Dijkstra
 * from goal over the reversed moves: out[v] = min over cells u that v moves to of out[u] + step_cost[u] (the
 * cost of entering u), the same float64 sums as scipy's dijkstra (any exact Dijkstra yields the same minima),
 * exact where at most limit and inf elsewhere (a cell is reached only through values <= limit, as in scipy).
 *   table     : (V * 4) int64 neighbour of each cell per non-stay move, -1 = none; the search runs along
 *               these edges from the goal (edge u -> v costs step_cost[u]), as scipy runs along the matrix rows
 *   step_cost : (V) float64, >= 0; out : (V) float64, written
 *   anchor    : >= 0: an A* toward this cell instead (cells row-major, width columns), keyed by
 *               g(v) + h(v), h(v) = min(step_cost) * |v - anchor|_1 (consistent: each move costs at least
 *               that much); once the anchor is settled with g(anchor) the search stops at the first key
 *               above g(anchor) + slack. out is then exact on the settled cells, those with
 *               g(v) + h(v) <= g(anchor) + slack (and g(v) <= limit), and inf on every other cell.
 * A binary heap with lazy deletion; its arrays are kept between calls (under the GIL).
 */

typedef struct { double d; int32_t v; } HE;

static void h_push(HE *h, int64_t *n, double d, int32_t v) {
    int64_t i = (*n)++;
    while (i > 0) {
        int64_t p = (i - 1) / 2;
        if (h[p].d <= d) break;
        h[i] = h[p];
        i = p;
    }
    h[i].d = d; h[i].v = v;
}

static HE h_pop(HE *h, int64_t *n) {
    HE top = h[0], last = h[--(*n)];
    int64_t i = 0, m = *n;
    for (;;) {
        int64_t c = 2 * i + 1;
        if (c >= m) break;
        if (c + 1 < m && h[c + 1].d < h[c].d) ++c;
        if (h[c].d >= last.d) break;
        h[i] = h[c];
        i = c;
    }
    if (m > 0) h[i] = last;
    return top;
}

/* The search both fields run. Per-cell arrays kept between calls and stamped per call (a cell's g is valid, it
 * is settled, it is blocked when its stamp is this call's), so a call writes only the cells it reaches. */
static double *lf_g = NULL;
static uint32_t *lf_gs = NULL, *lf_ds = NULL, *lf_bs = NULL;  /* stamps: g valid, settled, blocked */
static int64_t lf_cap = 0;
static uint32_t lf_gen = 0;
static HE *lf_heap = NULL;
static int64_t lf_heap_cap = 0;

static int lf_reserve(int64_t V) {
    if (V > lf_cap) {
        double *g = realloc(lf_g, sizeof(double) * (size_t)V);
        if (g) lf_g = g;
        uint32_t *a = realloc(lf_gs, sizeof(uint32_t) * (size_t)V);
        if (a) lf_gs = a;
        uint32_t *b = realloc(lf_ds, sizeof(uint32_t) * (size_t)V);
        if (b) lf_ds = b;
        uint32_t *c = realloc(lf_bs, sizeof(uint32_t) * (size_t)V);
        if (c) lf_bs = c;
        if (!g || !a || !b || !c) return -1;
        memset(lf_gs, 0, sizeof(uint32_t) * (size_t)V);
        memset(lf_ds, 0, sizeof(uint32_t) * (size_t)V);
        memset(lf_bs, 0, sizeof(uint32_t) * (size_t)V);
        lf_cap = V;
        lf_gen = 0;
    }
    if (++lf_gen == 0) {  /* the stamps wrapped: clear them once */
        memset(lf_gs, 0, sizeof(uint32_t) * (size_t)lf_cap);
        memset(lf_ds, 0, sizeof(uint32_t) * (size_t)lf_cap);
        memset(lf_bs, 0, sizeof(uint32_t) * (size_t)lf_cap);
        lf_gen = 1;
    }
    return 0;
}

static int lf_push(int64_t *n, double d, int32_t v) {
    if (*n + 1 > lf_heap_cap) {
        int64_t cap = lf_heap_cap ? 2 * lf_heap_cap : 1024;
        HE *h = realloc(lf_heap, sizeof(HE) * (size_t)cap);
        if (!h) return -1;
        lf_heap = h;
        lf_heap_cap = cap;
    }
    h_push(lf_heap, n, d, v);
    return 0;
}

/* The Dijkstra (anchor < 0) or A* toward anchor of cost_field from goal, after lf_reserve: the cost of entering
 * cell u is cost[u] (cost given) or 1, plus block_cost where u's blocked stamp is this call's (cost NULL). cmin:
 * the heuristic's weight. Each settled cell is appended to (*cells, *vals) in order, its value g, plus its own
 * surcharge with add_own. NULL on success, else the complaint. */
static const char *field_search(const int64_t *table, int64_t V, const double *cost, double block_cost, int64_t goal,
                                double limit, int64_t anchor, int64_t width, double slack, double cmin, int add_own,
                                int64_t **cells, double **vals, int64_t *ns) {
    uint32_t gen = lf_gen;
    int64_t n = 0, cap = 0, ar = anchor >= 0 ? anchor / width : 0, ac = anchor >= 0 ? anchor % width : 0;
    double stop = INFINITY;
    *ns = 0;
    lf_g[goal] = 0.0; lf_gs[goal] = gen;
    if (lf_push(&n, anchor >= 0 ? cmin * (double)(llabs(goal / width - ar) + llabs(goal % width - ac)) : 0.0, (int32_t)goal))
        return "out of memory";
    while (n > 0) {
        HE e = h_pop(lf_heap, &n);
        if (lf_ds[e.v] == gen) continue;
        if (e.d > stop) break;
        lf_ds[e.v] = gen;
        double g = lf_g[e.v];
        double extra = !cost && lf_bs[e.v] == gen ? block_cost : 0.0, w = cost ? cost[e.v] : 1.0 + extra;
        if (*ns == cap) {
            cap = cap ? 2 * cap : 256;
            int64_t *c2 = realloc(*cells, sizeof(int64_t) * (size_t)cap);
            if (c2) *cells = c2;
            double *v2 = realloc(*vals, sizeof(double) * (size_t)cap);
            if (v2) *vals = v2;
            if (!c2 || !v2) return "out of memory";
        }
        (*cells)[*ns] = e.v;
        (*vals)[(*ns)++] = add_own ? g + extra : g;
        if (e.v == anchor) stop = g + slack;
        for (int q = 0; q < 4; ++q) {
            int64_t u = table[(int64_t)e.v * 4 + q];
            if (u < 0) continue;
            if (u >= V) return "a neighbour outside the map";
            double nd = g + w, gu = lf_gs[u] == gen ? lf_g[u] : INFINITY;
            if (lf_ds[u] == gen || !(nd <= limit) || !(nd < gu)) continue;
            lf_g[u] = nd; lf_gs[u] = gen;
            if (lf_push(&n, anchor >= 0 ? nd + cmin * (double)(llabs(u / width - ar) + llabs(u % width - ac)) : nd, (int32_t)u))
                return "out of memory";
        }
    }
    return NULL;
}

static PyObject *cost_field_c(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *otab, *ocost, *oout;
    long long goal, anchor = -1, width = 1;
    double limit, slack = 0.0;
    if (!PyArg_ParseTuple(args, "OOLdO|LLd", &otab, &ocost, &goal, &limit, &oout, &anchor, &width, &slack)) return NULL;
    Py_buffer bt, bc, bo;
    if (get_buf(otab, &bt, 8, "table")) return NULL;
    if (get_buf(ocost, &bc, 8, "step_cost")) { PyBuffer_Release(&bt); return NULL; }
    if (PyObject_GetBuffer(oout, &bo, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE | PyBUF_FORMAT) < 0) {
        PyBuffer_Release(&bt); PyBuffer_Release(&bc); return NULL;
    }
    int64_t V = bc.len / 8, ns = 0;
    const double *cost = bc.buf;
    double *out = bo.buf, cmin = INFINITY;
    const char *bad = (bo.itemsize != 8 || bo.len != bc.len || bt.len != 4 * bc.len || goal < 0 || goal >= V || !(limit >= 0)
                       || anchor >= V || width < 1 || (anchor >= 0 && V % width) || !(slack >= 0))
        ? "the table, the costs, the output, the goal, the limit or the anchor disagree" : NULL;
    for (int64_t v = 0; !bad && v < V; ++v) {
        if (!(cost[v] >= 0)) bad = "a step cost is negative or NaN";
        else if (cost[v] < cmin) cmin = cost[v];
    }
    int64_t *cells = NULL;
    double *vals = NULL;
    if (!bad && lf_reserve(V)) bad = "out of memory";
    if (!bad) bad = field_search(bt.buf, V, cost, 0.0, goal, limit, anchor, width, slack, anchor >= 0 ? cmin : 0.0, 0,
                                 &cells, &vals, &ns);
    if (!bad) {
        for (int64_t v = 0; v < V; ++v) out[v] = INFINITY;
        for (int64_t i = 0; i < ns; ++i) out[cells[i]] = vals[i];
    }
    free(cells); free(vals);
    PyBuffer_Release(&bt); PyBuffer_Release(&bc); PyBuffer_Release(&bo);
    if (bad) { PyErr_Format(PyExc_ValueError, "_lacam.cost_field: %s", bad); return NULL; }
    Py_RETURN_NONE;
}

/* ---------------------------------------------------------------- the lead's field, sparse (llmdr.strategies.LeadField)
 *
 * lead_field(table, goal, blocked, block_cost, anchor, width, slack) -> (cells, values): cost_field's A* toward
 * anchor with step_cost 1 on every cell and 1 + block_cost on the blocked ones (a cell listed twice counts once),
 * returning only the settled cells (as bytes: int64 cells in the order they were settled, float64 values) and
 * each one's value plus its own surcharge (the field LeadField reads). The work is the cells the search reaches:
 * nothing of the map's size is written per call.
 */
static PyObject *lead_field_c(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *otab, *oblk;
    long long goal, anchor, width;
    double block_cost, slack;
    if (!PyArg_ParseTuple(args, "OLOdLLd", &otab, &goal, &oblk, &block_cost, &anchor, &width, &slack)) return NULL;
    Py_buffer bt, bb;
    if (get_buf(otab, &bt, 8, "table")) return NULL;
    if (get_buf(oblk, &bb, 8, "blocked")) { PyBuffer_Release(&bt); return NULL; }
    int64_t V = bt.len / 32, k = bb.len / 8, ns = 0, distinct = 0;
    const int64_t *blk = bb.buf;
    const char *bad = (bt.len % 32 || goal < 0 || goal >= V || anchor < 0 || anchor >= V || width < 1 || V % width
                       || !(slack >= 0) || !(1.0 + block_cost >= 0)) ? "the table, goal, anchor, width, slack or cost disagree" : NULL;
    for (int64_t i = 0; !bad && i < k; ++i)
        if (blk[i] < 0 || blk[i] >= V) bad = "a blocked cell lies outside the map";
    if (!bad && lf_reserve(V)) bad = "out of memory";
    int64_t *cells = NULL;
    double *vals = NULL;
    if (!bad) {
        for (int64_t i = 0; i < k; ++i)
            if (lf_bs[blk[i]] != lf_gen) { lf_bs[blk[i]] = lf_gen; ++distinct; }
        double cmin = distinct < V ? 1.0 : 1.0 + block_cost;  /* min over the cells of 1 (+ block_cost) */
        if (distinct > 0 && 1.0 + block_cost < cmin) cmin = 1.0 + block_cost;
        bad = field_search(bt.buf, V, NULL, block_cost, goal, INFINITY, anchor, width, slack, cmin, 1, &cells, &vals, &ns);
    }
    PyBuffer_Release(&bt); PyBuffer_Release(&bb);
    PyObject *out = NULL;
    if (bad) PyErr_Format(PyExc_ValueError, "_lacam.lead_field: %s", bad);
    else out = Py_BuildValue("y#y#", (const char *)cells, (Py_ssize_t)(8 * ns), (const char *)vals, (Py_ssize_t)(8 * ns));
    free(cells); free(vals);
    return out;
}

/* ---------------------------------------------------------------- sampling noise (llmdr.learned.local_policy)
 *
 * seeded_uniform(seed, step, low, high, out): out[i] = the i-th value of
 * numpy.random.default_rng((seed, step)).uniform(low, high, out.shape), bit for bit: NumPy's SeedSequence
 * (entropy = the words of seed then of step, each below 2**32 here; pool of 4 words), its PCG64 seeding
 * and PCG64's XSL-RR output, then low + (high - low) * (next >> 11) * 2**-53 as Generator.uniform does.
 * Built at one call per policy output instead of a Python Generator (tens of microseconds).
 */

#define SS_INIT_A 0x43b0d7e5u
#define SS_MULT_A 0x931e8875u
#define SS_INIT_B 0x8b51f9ddu
#define SS_MULT_B 0x58f38dedu
#define SS_MIX_L 0xca01f9ddu
#define SS_MIX_R 0x4973f715u

static uint32_t ss_hashmix(uint32_t value, uint32_t *hash_const) {
    value ^= *hash_const;
    *hash_const *= SS_MULT_A;
    value *= *hash_const;
    value ^= value >> 16;
    return value;
}

static uint32_t ss_mix(uint32_t x, uint32_t y) {
    uint32_t r = SS_MIX_L * x - SS_MIX_R * y;
    return r ^ (r >> 16);
}

/* The PCG64 generator of default_rng((seed, step)): state and increment as (high, low) 64-bit halves. */
typedef struct { uint64_t sh, sl, ih, il; } Pcg;

static void pcg_mul_add(Pcg *g) {  /* state = state * MULT + inc (mod 2**128) */
    const uint64_t mh = 2549297995355413924ULL, ml = 4865540595714422341ULL;
    __uint128_t lo = (__uint128_t)g->sl * ml;
    uint64_t hi = (uint64_t)(lo >> 64) + g->sh * ml + g->sl * mh;
    __uint128_t s = ((__uint128_t)hi << 64 | (uint64_t)lo) + ((__uint128_t)g->ih << 64 | g->il);
    g->sh = (uint64_t)(s >> 64); g->sl = (uint64_t)s;
}

static uint64_t pcg_next(Pcg *g) {
    pcg_mul_add(g);
    uint64_t x = g->sh ^ g->sl;
    unsigned rot = (unsigned)(g->sh >> 58);
    return (x >> rot) | (x << ((64 - rot) & 63));
}

static void pcg_seed(Pcg *g, uint32_t seed, uint32_t step) {
    uint32_t entropy[4] = {seed, step, 0, 0}, pool[4], hc = SS_INIT_A;
    for (int i = 0; i < 4; ++i) pool[i] = ss_hashmix(entropy[i], &hc);
    for (int src = 0; src < 4; ++src)
        for (int dst = 0; dst < 4; ++dst)
            if (src != dst) pool[dst] = ss_mix(pool[dst], ss_hashmix(pool[src], &hc));
    uint32_t words[8], hb = SS_INIT_B;
    for (int i = 0; i < 8; ++i) {
        uint32_t v = pool[i % 4] ^ hb;
        hb *= SS_MULT_B;
        v *= hb;
        words[i] = v ^ (v >> 16);
    }
    uint64_t v[4];
    for (int i = 0; i < 4; ++i) v[i] = (uint64_t)words[2 * i] | (uint64_t)words[2 * i + 1] << 32;
    /* pcg64_set_seed: initstate = v0:v1, initseq = v2:v3; srandom: state 0, inc = initseq << 1 | 1, step,
       state += initstate, step */
    g->ih = v[2] << 1 | v[3] >> 63; g->il = v[3] << 1 | 1u;
    g->sh = 0; g->sl = 0;
    pcg_mul_add(g);
    __uint128_t st = ((__uint128_t)g->sh << 64 | g->sl) + ((__uint128_t)v[0] << 64 | v[1]);
    g->sh = (uint64_t)(st >> 64); g->sl = (uint64_t)st;
    pcg_mul_add(g);
}

static PyObject *seeded_uniform_c(PyObject *self, PyObject *args) {
    (void)self;
    unsigned long long seed, step;
    double low, high;
    PyObject *oout;
    if (!PyArg_ParseTuple(args, "KKddO", &seed, &step, &low, &high, &oout)) return NULL;
    if (seed > 0xffffffffULL || step > 0xffffffffULL) {
        PyErr_SetString(PyExc_ValueError, "_lacam.seeded_uniform: seed and step must be below 2**32");
        return NULL;
    }
    Py_buffer bo;
    if (PyObject_GetBuffer(oout, &bo, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE | PyBUF_FORMAT) < 0) return NULL;
    if (bo.itemsize != 8 || !bo.format || bo.format[0] != 'd') {
        PyBuffer_Release(&bo);
        PyErr_SetString(PyExc_ValueError, "_lacam.seeded_uniform: out must be float64");
        return NULL;
    }
    Pcg g;
    pcg_seed(&g, (uint32_t)seed, (uint32_t)step);
    double *out = bo.buf, range = high - low;
    for (Py_ssize_t i = 0; i < bo.len / 8; ++i) out[i] = low + range * ((double)(pcg_next(&g) >> 11) * (1.0 / 9007199254740992.0));
    PyBuffer_Release(&bo);
    Py_RETURN_NONE;
}

/* ---------------------------------------------------------------- a knot's BFS levels (llmdr.knots.bfs_levels)
 *
 * bfs_levels(neighbours, sources, allowed, radius, out): out[v] = the BFS level of cell v from the allowed
 * sources over the allowed cells (moves 1..4 of the neighbour table), levels above radius not expanded
 * (radius < 0: no limit), -1 where not reached.
 *   neighbours : (V * 5) int64 flat neighbour per action, -1 blocked; sources : (k) int64 flat cells
 *   allowed    : (V) uint8 (bool); out : (V) int64, written
 */
static PyObject *bfs_levels_c(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *on, *os, *oa, *oo;
    long long radius;
    if (!PyArg_ParseTuple(args, "OOOLO", &on, &os, &oa, &radius, &oo)) return NULL;
    Py_buffer bn, bs, ba, bo;
    if (get_buf(on, &bn, 8, "neighbours")) return NULL;
    if (get_buf(os, &bs, 8, "sources")) { PyBuffer_Release(&bn); return NULL; }
    if (get_buf(oa, &ba, 1, "allowed")) { PyBuffer_Release(&bn); PyBuffer_Release(&bs); return NULL; }
    if (PyObject_GetBuffer(oo, &bo, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE) < 0) {
        PyBuffer_Release(&bn); PyBuffer_Release(&bs); PyBuffer_Release(&ba); return NULL;
    }
    Py_ssize_t V = ba.len, k = bs.len / 8;
    const int64_t *nb = bn.buf, *src = bs.buf;
    const uint8_t *allowed = ba.buf;
    int64_t *level = bo.buf;
    const char *bad = (bn.len != 40 * V || bo.len != 8 * V) ? "neighbours, allowed and out disagree" : NULL;
    for (Py_ssize_t i = 0; !bad && i < k; ++i)
        if (src[i] < 0 || src[i] >= V) bad = "a source lies outside the map";
    int64_t *queue = bad ? NULL : malloc(sizeof(int64_t) * (size_t)(V ? V : 1));
    if (!bad && !queue) bad = "out of memory";
    if (!bad) {
        for (Py_ssize_t v = 0; v < V; ++v) level[v] = -1;
        Py_ssize_t head = 0, tail = 0;
        for (Py_ssize_t i = 0; i < k; ++i)
            if (allowed[src[i]] && level[src[i]] < 0) { level[src[i]] = 0; queue[tail++] = src[i]; }
        while (head < tail) {
            int64_t u = queue[head++];
            if (radius >= 0 && level[u] >= radius) continue;
            for (int a = 1; a < 5; ++a) {
                int64_t v = nb[u * 5 + a];
                if (v < 0 || v >= V || !allowed[v] || level[v] >= 0) continue;
                level[v] = level[u] + 1;
                queue[tail++] = v;
            }
        }
    }
    free(queue);
    PyBuffer_Release(&bn); PyBuffer_Release(&bs); PyBuffer_Release(&ba); PyBuffer_Release(&bo);
    if (bad) { PyErr_Format(PyExc_ValueError, "_lacam.bfs_levels: %s", bad); return NULL; }
    Py_RETURN_NONE;
}

/* ---------------------------------------------------------------- the step rules (llmdr.env.resolve_conflicts)
 *
 * resolve_conflicts(current, proposed, scratch, out): out = the flat cells after one step of the swap and vertex
 * rules, applied until no conflict is left, as llmdr.env.resolve_conflicts computes them: an agent moving into
 * the cell of an agent moving into its own (a swap) stays, and of the agents wanting one cell an agent that stays
 * wins, else the lowest index; the others stay (which may start new conflicts).
 *   current, proposed : (n) int64 flat cells (proposed already legal on the map); out : (n) int64, written
 *   scratch           : (2 V) int32, -1 everywhere on entry and on return (V cells): the agent on each cell now
 *                       (the highest index where several are) and each wanted cell's winner
 */
static PyObject *resolve_conflicts_c(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *oc, *op, *os, *oo;
    if (!PyArg_ParseTuple(args, "OOOO", &oc, &op, &os, &oo)) return NULL;
    Py_buffer bc, bp, bs, bo;
    if (get_buf(oc, &bc, 8, "current")) return NULL;
    if (get_buf(op, &bp, 8, "proposed")) { PyBuffer_Release(&bc); return NULL; }
    if (PyObject_GetBuffer(os, &bs, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE) < 0) { PyBuffer_Release(&bc); PyBuffer_Release(&bp); return NULL; }
    if (PyObject_GetBuffer(oo, &bo, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE) < 0) {
        PyBuffer_Release(&bc); PyBuffer_Release(&bp); PyBuffer_Release(&bs); return NULL;
    }
    Py_ssize_t n = bc.len / 8, V = bs.len / 8;
    const int64_t *cur = bc.buf, *prop = bp.buf;
    int32_t *at = bs.buf, *claim = at + V;
    int64_t *nxt = bo.buf;
    const char *bad = (bp.len != bc.len || bo.len != bc.len || bs.len % 8 || n > INT32_MAX) ? "current, proposed, scratch and out disagree" : NULL;
    for (Py_ssize_t i = 0; !bad && i < n; ++i)
        if (cur[i] < 0 || cur[i] >= V || prop[i] < 0 || prop[i] >= V) bad = "a cell lies outside the map";
    if (bad) {
        PyErr_Format(PyExc_ValueError, "_lacam.resolve_conflicts: %s", bad);
        PyBuffer_Release(&bc); PyBuffer_Release(&bp); PyBuffer_Release(&bs); PyBuffer_Release(&bo);
        return NULL;
    }
    uint8_t *rev = malloc((size_t)(n ? n : 1));
    if (!rev) {
        PyBuffer_Release(&bc); PyBuffer_Release(&bp); PyBuffer_Release(&bs); PyBuffer_Release(&bo);
        return PyErr_NoMemory();
    }
    for (Py_ssize_t i = 0; i < n; ++i) { at[cur[i]] = (int32_t)i; nxt[i] = prop[i]; }
    for (int changed = 1; changed;) {
        changed = 0;
        for (Py_ssize_t i = 0; i < n; ++i) {  /* each wanted cell's winner: a staying agent, else the lowest index */
            int64_t c = nxt[i], w = claim[c];
            if (w < 0 || (nxt[i] == cur[i] && nxt[w] != cur[w])) claim[c] = (int32_t)i;
        }
        for (Py_ssize_t i = 0; i < n; ++i) {  /* a moving agent in a swap or not its cell's winner stays */
            int64_t c = nxt[i], j = at[c];
            rev[i] = c != cur[i] && ((j >= 0 && j != i && nxt[j] == cur[i]) || claim[c] != i);
        }
        for (Py_ssize_t i = 0; i < n; ++i) {
            claim[nxt[i]] = -1;
            if (rev[i]) { nxt[i] = cur[i]; changed = 1; }
        }
    }
    free(rev);
    for (Py_ssize_t i = 0; i < n; ++i) at[cur[i]] = -1;
    PyBuffer_Release(&bc); PyBuffer_Release(&bp); PyBuffer_Release(&bs); PyBuffer_Release(&bo);
    Py_RETURN_NONE;
}

/* ---------------------------------------------------------------- the learned policy's window memo (llmdr.learned.window_memo)
 *
 * The memo's store holds up to cap windows of row bytes each (a ring: the oldest is overwritten first) and a
 * hash table over them with linear probing: table (T,) int64 holds a store slot or -1 (empty), keys (T,)
 * uint64 the hash of that slot's window, T a power of two of at least 2 cap (so the table is at most half full);
 * slot_hash (cap,) uint64 the hash of each slot's window.
 *
 * memo_find(rows, store, keys, table, hashes, slots, outs, raw, miss) -> misses: hashes[i] = the hash of row i of
 *   rows (of its bytes, see row_hash), slots[i] = the slot of a stored window equal to it byte for byte, or -1;
 *   for a found row, raw[i] = outs[slots[i]] (float64 rows of the same length); miss[:misses] = the rows not found.
 * memo_put(rows, hashes, store, keys, table, slot_hash, cursor, size, slots) -> (cursor, size): store the rows
 *   (at most cap of them) at the cursor, each dropping the window it overwrites from the table; slots[i] = the
 *   slot of row i.
 */
static inline uint64_t rh_mix(uint64_t h) {
    h ^= h >> 33; h *= 0xff51afd7ed558ccdULL;
    h ^= h >> 33; h *= 0xc4ceb9fe1a85ec53ULL;
    return h ^ (h >> 33);
}

#if defined(__SIZEOF_INT128__)
static inline uint64_t rh_mum(uint64_t a, uint64_t b) { /* the 128-bit product, folded */
    __uint128_t r = (__uint128_t)a * b;
    return (uint64_t)r ^ (uint64_t)(r >> 64);
}
#else
static inline uint64_t rh_mum(uint64_t a, uint64_t b) { return rh_mix(a) * (b | 1); }
#endif

/* Each 16-byte block's two words, xored with secrets that step on from block to block (so a block's place
 * counts), multiplied and folded; the blocks' products summed over two lanes, then mixed with the length. */
static uint64_t row_hash(const unsigned char *p, size_t len) {
    const uint64_t step0 = 0x9e3779b97f4a7c15ULL, step1 = 0xd6e8feb86659fd93ULL;
    uint64_t s0 = 0x243f6a8885a308d3ULL, s1 = 0x13198a2e03707344ULL, a = 0, b = 0;
    size_t i = 0;
    for (; i + 32 <= len; i += 32) {
        uint64_t w[4];
        memcpy(w, p + i, 32);
        a += rh_mum(w[0] ^ s0, w[1] ^ s1);
        s0 += step0; s1 += step1;
        b += rh_mum(w[2] ^ s0, w[3] ^ s1);
        s0 += step0; s1 += step1;
    }
    uint64_t tail[2] = {0, 0};
    memcpy(tail, p + i, len - i < 16 ? len - i : 16);
    a += rh_mum(tail[0] ^ s0, tail[1] ^ s1);
    if (len - i > 16) {
        uint64_t more[2] = {0, 0};
        memcpy(more, p + i + 16, len - i - 16);
        s0 += step0; s1 += step1;
        b += rh_mum(more[0] ^ s0, more[1] ^ s1);
    }
    return rh_mix(a ^ rh_mix(b + step0) ^ (uint64_t)len);
}

typedef struct {
    Py_buffer rows, store, keys, table;
    Py_ssize_t n, row, cap, mask;
} MemoBufs;

static void memo_release(MemoBufs *m) {
    Py_buffer *b[4] = {&m->rows, &m->store, &m->keys, &m->table};
    for (int i = 0; i < 4; ++i) if (b[i]->obj) PyBuffer_Release(b[i]);
}

/* The four shared buffers, checked: rows of the store's row length, a power-of-two table of at least 2 cap. */
static int memo_bufs(PyObject *orows, PyObject *ostore, PyObject *okeys, PyObject *otable, Py_ssize_t n, MemoBufs *m,
                     const char *who) {
    memset(m, 0, sizeof(*m));
    if (PyObject_GetBuffer(orows, &m->rows, PyBUF_C_CONTIGUOUS) < 0) return -1;
    if (PyObject_GetBuffer(ostore, &m->store, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE) < 0 ||
        PyObject_GetBuffer(okeys, &m->keys, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE) < 0 ||
        PyObject_GetBuffer(otable, &m->table, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE) < 0) { memo_release(m); return -1; }
    m->n = n;
    m->row = n ? m->rows.len / n : 0;
    m->cap = m->row ? m->store.len / m->row : 0;
    Py_ssize_t t = m->table.len / 8;
    m->mask = t - 1;
    int ok = n >= 0 && (n == 0 || (m->row > 0 && m->rows.len % n == 0 && m->store.len % m->row == 0)) &&
             m->keys.len == m->table.len && t > 0 && (t & (t - 1)) == 0 && (n == 0 || t >= 2 * m->cap);
    if (!ok) {
        PyErr_Format(PyExc_ValueError, "_lacam.%s: rows, store, keys and table disagree", who);
        memo_release(m);
        return -1;
    }
    return 0;
}

static Py_ssize_t memo_probe(const int64_t *table, const uint64_t *keys, Py_ssize_t mask, const unsigned char *store,
                             Py_ssize_t row, Py_ssize_t cap, const unsigned char *key, uint64_t h) {
    for (Py_ssize_t i = (Py_ssize_t)(h & (uint64_t)mask); table[i] >= 0; i = (i + 1) & mask)
        if (keys[i] == h && table[i] < cap && memcmp(key, store + table[i] * row, (size_t)row) == 0) return table[i];
    return -1;
}

static Py_ssize_t memo_lookup(const MemoBufs *m, const unsigned char *row, uint64_t h) {
    return memo_probe(m->table.buf, m->keys.buf, m->mask, m->store.buf, m->row, m->cap, row, h);
}

/* Drop slot s (hash h) from the table: backward-shift deletion keeps every probe run unbroken. */
static void memo_drop(MemoBufs *m, int64_t s, uint64_t h) {
    int64_t *table = m->table.buf;
    uint64_t *keys = m->keys.buf;
    Py_ssize_t i = (Py_ssize_t)(h & (uint64_t)m->mask);
    while (table[i] >= 0 && table[i] != s) i = (i + 1) & m->mask;
    if (table[i] < 0) return;
    for (Py_ssize_t j = i;;) {
        table[i] = -1;
        for (;;) {
            j = (j + 1) & m->mask;
            if (table[j] < 0) return;
            Py_ssize_t home = (Py_ssize_t)(keys[j] & (uint64_t)m->mask);
            int stays = i <= j ? (i < home && home <= j) : (i < home || home <= j);
            if (!stays) break;
        }
        table[i] = table[j]; keys[i] = keys[j];
        i = j;
    }
}

static PyObject *memo_find_c(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *orows, *ostore, *okeys, *otable, *oh, *osl, *oouts, *oraw, *omiss;
    if (!PyArg_ParseTuple(args, "OOOOOOOOO", &orows, &ostore, &okeys, &otable, &oh, &osl, &oouts, &oraw, &omiss)) return NULL;
    Py_buffer b[5];
    memset(b, 0, sizeof(b));
    PyObject *out[5] = {oh, osl, oouts, oraw, omiss};
    for (int k = 0; k < 5; ++k)
        if (PyObject_GetBuffer(out[k], &b[k], PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE) < 0) { release_all(b, 5); return NULL; }
    Py_ssize_t n = b[0].len / 8, misses = 0;
    MemoBufs m;
    Py_ssize_t width = n ? b[3].len / 8 / n : 0;
    if (b[0].len % 8 || b[1].len != b[0].len || b[4].len != b[0].len || (n && (b[3].len != 8 * n * width || width < 1))) {
        PyErr_SetString(PyExc_ValueError, "_lacam.memo_find: hashes, slots, raw and miss must hold one row each per row");
        release_all(b, 5);
        return NULL;
    }
    if (memo_bufs(orows, ostore, okeys, otable, n, &m, "memo_find")) { release_all(b, 5); return NULL; }
    if (n && b[2].len != 8 * width * m.cap) {
        PyErr_SetString(PyExc_ValueError, "_lacam.memo_find: outs must hold one float64 row of raw's length per slot");
        memo_release(&m); release_all(b, 5);
        return NULL;
    }
    uint64_t *hashes = b[0].buf;
    int64_t *slots = b[1].buf, *miss = b[4].buf;
    const double *outs = b[2].buf;
    double *raw = b[3].buf;
    for (Py_ssize_t i = 0; i < n; ++i) {
        const unsigned char *row = (const unsigned char *)m.rows.buf + i * m.row;
        hashes[i] = row_hash(row, (size_t)m.row);
        slots[i] = m.cap ? memo_lookup(&m, row, hashes[i]) : -1;
        if (slots[i] >= 0) memcpy(raw + i * width, outs + slots[i] * width, sizeof(double) * (size_t)width);
        else miss[misses++] = i;
    }
    memo_release(&m); release_all(b, 5);
    return PyLong_FromSsize_t(misses);
}

static PyObject *memo_put_c(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *orows, *oh, *ostore, *okeys, *otable, *osh, *osl;
    long long cursor, size;
    if (!PyArg_ParseTuple(args, "OOOOOOLLO", &orows, &oh, &ostore, &okeys, &otable, &osh, &cursor, &size, &osl)) return NULL;
    Py_buffer bh, bsh, bsl;
    if (get_buf(oh, &bh, 8, "hashes")) return NULL;
    if (PyObject_GetBuffer(osh, &bsh, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE) < 0) { PyBuffer_Release(&bh); return NULL; }
    if (PyObject_GetBuffer(osl, &bsl, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE) < 0) {
        PyBuffer_Release(&bh); PyBuffer_Release(&bsh); return NULL;
    }
    MemoBufs m;
    Py_ssize_t n = bh.len / 8;
    if (memo_bufs(orows, ostore, okeys, otable, n, &m, "memo_put")) {
        PyBuffer_Release(&bh); PyBuffer_Release(&bsh); PyBuffer_Release(&bsl); return NULL;
    }
    if (bsl.len != bh.len || (n && (bsh.len != 8 * m.cap || n > m.cap || cursor < 0 || cursor >= m.cap || size < 0 || size > m.cap))) {
        PyErr_SetString(PyExc_ValueError, "_lacam.memo_put: hashes, slot hashes, slots, cursor or size disagree with the store");
        memo_release(&m); PyBuffer_Release(&bh); PyBuffer_Release(&bsh); PyBuffer_Release(&bsl);
        return NULL;
    }
    const uint64_t *hashes = bh.buf;
    uint64_t *slot_hash = bsh.buf, *keys = m.keys.buf;
    int64_t *slots = bsl.buf, *table = m.table.buf;
    for (Py_ssize_t r = 0; r < n; ++r) {
        int64_t s = cursor;
        if (s < size) memo_drop(&m, s, slot_hash[s]);
        memcpy((unsigned char *)m.store.buf + s * m.row, (const unsigned char *)m.rows.buf + r * m.row, (size_t)m.row);
        Py_ssize_t i = (Py_ssize_t)(hashes[r] & (uint64_t)m.mask);
        while (table[i] >= 0) i = (i + 1) & m.mask;
        table[i] = s; keys[i] = hashes[r];
        slot_hash[s] = hashes[r];
        slots[r] = s;
        cursor = (cursor + 1) % m.cap;
        if (size < m.cap) ++size;
    }
    memo_release(&m); PyBuffer_Release(&bh); PyBuffer_Release(&bsh); PyBuffer_Release(&bsl);
    return Py_BuildValue("LL", cursor, size);
}

static PyMethodDef methods[] = {
    {"bfs_grid", bfs_grid_c, METH_VARARGS, "A BFS distance field over a grid's blocked-cell mask (see llmdr.distances)."},
    {"search", search, METH_VARARGS, "LaCAM / LaCAM* search over one group of agents (see llmdr.lacam)."},
    {"pibt_step", pibt_step_c, METH_VARARGS, "One PIBT step (see llmdr.pibt.pibt_step)."},
    {"joint_search", joint_search_c, METH_VARARGS, "The local joint search over 2-3 agents (see llmdr.joint)."},
    {"observe", observe_c, METH_VARARGS, "Every agent's observation window (see llmdr.observations)."},
    {"bfs_levels", bfs_levels_c, METH_VARARGS, "A knot's multi-source BFS levels (see llmdr.knots.bfs_levels)."},
    {"resolve_conflicts", resolve_conflicts_c, METH_VARARGS, "The swap and vertex rules of one step (see llmdr.env)."},
    {"memo_find", memo_find_c, METH_VARARGS, "The window memo's slot of each row, or -1 (see llmdr.learned.window_memo)."},
    {"memo_put", memo_put_c, METH_VARARGS, "Store rows in the window memo (see llmdr.learned.window_memo)."},
    {"seeded_uniform", seeded_uniform_c, METH_VARARGS, "numpy.random.default_rng((seed, step)).uniform(low, high) into out."},
    {"cost_field", cost_field_c, METH_VARARGS, "The lead's bounded cost field (see llmdr.strategies.CellGraph)."},
    {"lead_field", lead_field_c, METH_VARARGS, "The lead's field on the cells its A* settles (see llmdr.strategies.LeadField)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_lacam", "Compiled LaCAM search of llmdr.lacam.", -1, methods,
                                   NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__lacam(void) { return PyModule_Create(&module); }
