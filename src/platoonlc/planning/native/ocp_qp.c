/* The planner's QP through HPIPM's C API (the fast backend's QP solver, docs/solver.md).
 *
 * One handle holds the dimensions, the QP, its solution, the IPM arguments and workspace of
 * one QP shape, allocated once; a solve copies the stage blocks in, solves, and copies the
 * step out, with no allocation. The caller (platoonlc.planning.hpipm) lays the blocks out
 * as described at plc_qp_stage_size.
 *
 * Stage k = 0..N has the variables [u_k; x_k]: nu inputs (none at k = N) and nx states
 * (none at k = 0: the initial state is fixed, its step is 0, so it is left out). The
 * variables named at creation have box bounds (a handle per pattern of finite bounds); a
 * bound that is infinite on one side is masked out there (its value clamped).
 * Stage k < N has ng general rows D_k u_k + C_k x_k in [lg_k, ug_k], likewise masked.
 * With n2 > 0 the QP is partially condensed to n2 stages before the IPM solves it.
 *
 * A solve may be warm-started: the caller keeps a buffer of plc_qp_warm_size doubles per
 * handle and stream of QPs (a CAV's own solves), in which a converged solve leaves its
 * multipliers and slacks; the next solve of that stream starts from them, its primal and
 * equality multipliers at 0 (the QP is in the step, which is 0 at a converged iterate),
 * and is solved again from HPIPM's cold start if it does not converge so.
 *
 * After a solve that fails, plc_qp_infeasibility tells whether the QP has no solution at
 * all: it builds a certificate of infeasibility (Farkas' lemma) from the multipliers that
 * the failed interior-point iterations left, which grow along such a certificate when the
 * QP is infeasible.
 */
#include <math.h>
#include <stdlib.h>

#include "hpipm_d_ocp_qp.h"
#include "hpipm_d_ocp_qp_dim.h"
#include "hpipm_d_ocp_qp_ipm.h"
#include "hpipm_d_ocp_qp_sol.h"
#include "hpipm_d_part_cond.h"
#include "blasfeo_d_aux.h"

/* Bounds beyond this are treated as absent (masked out). */
#define PLC_BIG 1e9
/* Scratch doubles per (nx + nu + ng + 1): a solve's bounds and masks take 4, the
 * certificate of plc_qp_infeasibility 7. */
#define SCRATCH_PER 7

typedef struct {
    int N, nx, nu, ng, n2;
    double tol_comp; /* the complementarity tolerance the IPM argument holds now */
    struct d_ocp_qp_dim dim, dim2;
    struct d_ocp_qp qp, qp2;
    struct d_ocp_qp_sol sol, sol2;
    struct d_ocp_qp_ipm_arg arg;
    struct d_ocp_qp_ipm_ws ws;
    struct d_part_cond_qp_arg cond_arg;
    struct d_part_cond_qp_ws cond_ws;
    int *block_size;
    int *nbu, *nbx;  /* boxed inputs and states per stage */
    int *idxbu, *idxbx; /* their indices, (N + 1) x nu and (N + 1) x nx (first nbu/nbx used) */
    double *scratch; /* bounds, masks and multipliers of one stage (SCRATCH_PER doubles
                      * per variable and row, and for the certificate's vectors) */
    void *mem[3];    /* the memory of the HPIPM structures, in three blocks */
} plc_qp;

/* Doubles per stage record, in this order (column-major matrices):
 * A (nx x nx), B (nx x nu), b (nx): x_{k+1} = A x_k + B u_k + b (k < N; A of k = 0 unused);
 * Q (nx x nx), S (nu x nx), R (nu x nu), q (nx), r (nu): the cost of stage k;
 * C (ng x nx), D (ng x nu), lg (ng), ug (ng): the general rows (k < N);
 * lbx (nx), ubx (nx), lbu (nu), ubu (nu): the box bounds.
 * Entries a stage does not have (x at k = 0; u, rows and dynamics at k = N) are ignored. */
int plc_qp_stage_size(int nx, int nu, int ng)
{
    return nx * nx + nx * nu + nx + nx * nx + nu * nx + nu * nu + nx + nu
           + ng * nx + ng * nu + 2 * ng + 2 * nx + 2 * nu;
}

/* Stage k's record in `blocks`, its parts named (the layout of plc_qp_stage_size). */
typedef struct {
    const double *A, *B, *b, *Q, *S, *R, *q, *r, *C, *D, *lg, *ug, *lbx, *ubx, *lbu, *ubu;
} stage_record;

static stage_record record(const plc_qp *h, const double *blocks, int k)
{
    int nx = h->nx, nu = h->nu, ng = h->ng;
    stage_record s;
    s.A = blocks + (size_t)k * plc_qp_stage_size(nx, nu, ng);
    s.B = s.A + nx * nx; s.b = s.B + nx * nu; s.Q = s.b + nx; s.S = s.Q + nx * nx;
    s.R = s.S + nu * nx; s.q = s.R + nu * nu; s.r = s.q + nx; s.C = s.r + nu;
    s.D = s.C + ng * nx; s.lg = s.D + ng * nu; s.ug = s.lg + ng; s.lbx = s.ug + ng;
    s.ubx = s.lbx + nx; s.lbu = s.ubx + nx; s.ubu = s.lbu + nu;
    return s;
}

static size_t align64(size_t n) { return (n + 63) / 64 * 64; }

void plc_qp_free(plc_qp *h)
{
    if (h == NULL)
        return;
    for (int i = 0; i < 3; i++)
        free(h->mem[i]);
    free(h->block_size);
    free(h->nbu); free(h->nbx); free(h->idxbu); free(h->idxbx);
    free(h->scratch);
    free(h);
}

/* A 64-byte aligned pointer into a fresh block of n bytes (plus the alignment), kept in
 * h->mem[i] for plc_qp_free. */
static char *block(plc_qp *h, int i, size_t n)
{
    h->mem[i] = malloc(n + 64);
    return h->mem[i] ? (char *)align64((size_t)h->mem[i]) : NULL;
}

/* opts: mode (0 speed_abs, 1 speed, 2 balance, 3 robust), iter_max, mu0, tol_stat, tol_eq,
 * tol_ineq, tol_comp. boxed: for every variable, in the order of the step ([u_k; x_k] per
 * stage, x_0 left out), 1 if it has a box bound (a finite bound on either side), 0 if it
 * is free; NULL boxes every variable. Returns NULL if memory cannot be had. */
plc_qp *plc_qp_create(int N, int nx, int nu, int ng, int n2, const double *opts,
                      const int *boxed)
{
    plc_qp *h = calloc(1, sizeof(plc_qp));
    if (h == NULL)
        return NULL;
    h->N = N; h->nx = nx; h->nu = nu; h->ng = ng;
    h->n2 = (n2 > 0 && n2 < N) ? n2 : 0;
    int *dims = calloc(4 * (N + 1), sizeof(int));
    h->block_size = calloc(N + 1, sizeof(int));
    h->scratch = malloc(sizeof(double) * SCRATCH_PER * (nx + nu + ng + 1));
    h->nbu = calloc(N + 1, sizeof(int));
    h->nbx = calloc(N + 1, sizeof(int));
    h->idxbu = calloc((size_t)(N + 1) * nu, sizeof(int));
    h->idxbx = calloc((size_t)(N + 1) * nx, sizeof(int));
    if (!dims || !h->block_size || !h->scratch || !h->nbu || !h->nbx || !h->idxbu
            || !h->idxbx) {
        free(dims);
        plc_qp_free(h);
        return NULL;
    }
    int *nxs = dims, *nus = nxs + N + 1, *nbx = h->nbx, *nbu = h->nbu;
    int *ngs = nus + N + 1, *zero = ngs + N + 1;
    const int *bx = boxed;
    for (int k = 0; k <= N; k++) {
        nxs[k] = k == 0 ? 0 : nx;
        nus[k] = k == N ? 0 : nu;
        ngs[k] = k == N ? 0 : ng;
        for (int i = 0; i < nus[k]; i++, bx = bx ? bx + 1 : NULL)
            if (bx == NULL || *bx)
                h->idxbu[k * nu + nbu[k]++] = i;
        for (int i = 0; i < nxs[k]; i++, bx = bx ? bx + 1 : NULL)
            if (bx == NULL || *bx)
                h->idxbx[k * nx + nbx[k]++] = i;
    }
    size_t s_dim = align64(d_ocp_qp_dim_memsize(N));
    size_t s_dim2 = h->n2 ? align64(d_ocp_qp_dim_memsize(h->n2)) : 0;
    char *p = block(h, 0, s_dim + s_dim2);
    if (p == NULL)
        goto fail;
    d_ocp_qp_dim_create(N, &h->dim, p);
    p += s_dim;
    d_ocp_qp_dim_set_all(nxs, nus, nbx, nbu, ngs, zero, zero, zero, &h->dim);
    struct d_ocp_qp_dim *sdim = &h->dim; /* the dimensions the IPM solves */
    if (h->n2) {
        d_ocp_qp_dim_create(h->n2, &h->dim2, p);
        d_part_cond_qp_compute_block_size(N, h->n2, h->block_size);
        d_part_cond_qp_compute_dim(&h->dim, h->block_size, &h->dim2);
        sdim = &h->dim2;
    }
    size_t s_qp = align64(d_ocp_qp_memsize(&h->dim));
    size_t s_sol = align64(d_ocp_qp_sol_memsize(&h->dim));
    size_t s_qp2 = h->n2 ? align64(d_ocp_qp_memsize(sdim)) : 0;
    size_t s_sol2 = h->n2 ? align64(d_ocp_qp_sol_memsize(sdim)) : 0;
    size_t s_carg = h->n2 ? align64(d_part_cond_qp_arg_memsize(h->n2)) : 0;
    size_t s_arg = align64(d_ocp_qp_ipm_arg_memsize(sdim));
    p = block(h, 1, s_qp + s_sol + s_qp2 + s_sol2 + s_carg + s_arg);
    if (p == NULL)
        goto fail;
    d_ocp_qp_create(&h->dim, &h->qp, p); p += s_qp;
    d_ocp_qp_sol_create(&h->dim, &h->sol, p); p += s_sol;
    if (h->n2) {
        d_ocp_qp_create(sdim, &h->qp2, p); p += s_qp2;
        d_ocp_qp_sol_create(sdim, &h->sol2, p); p += s_sol2;
        d_part_cond_qp_arg_create(h->n2, &h->cond_arg, p); p += s_carg;
        d_part_cond_qp_arg_set_default(&h->cond_arg);
    }
    d_ocp_qp_ipm_arg_create(sdim, &h->arg, p);
    d_ocp_qp_ipm_arg_set_default((enum hpipm_mode)(int)opts[0], &h->arg);
    int iter_max = (int)opts[1];
    double mu0 = opts[2], t_stat = opts[3], t_eq = opts[4], t_ineq = opts[5], t_comp = opts[6];
    d_ocp_qp_ipm_arg_set_iter_max(&iter_max, &h->arg);
    d_ocp_qp_ipm_arg_set_mu0(&mu0, &h->arg);
    d_ocp_qp_ipm_arg_set_tol_stat(&t_stat, &h->arg);
    d_ocp_qp_ipm_arg_set_tol_eq(&t_eq, &h->arg);
    d_ocp_qp_ipm_arg_set_tol_ineq(&t_ineq, &h->arg);
    d_ocp_qp_ipm_arg_set_tol_comp(&t_comp, &h->arg);
    h->tol_comp = t_comp;
    /* the workspace is sized from the arguments, so it comes after them */
    size_t s_ws = align64(d_ocp_qp_ipm_ws_memsize(sdim, &h->arg));
    size_t s_cws = h->n2 ? align64(d_part_cond_qp_ws_memsize(&h->dim, h->block_size, sdim,
                                                              &h->cond_arg)) : 0;
    p = block(h, 2, s_ws + s_cws);
    if (p == NULL)
        goto fail;
    d_ocp_qp_ipm_ws_create(sdim, &h->arg, &h->ws, p); p += s_ws;
    if (h->n2)
        d_part_cond_qp_ws_create(&h->dim, h->block_size, sdim, &h->cond_arg, &h->cond_ws, p);
    for (int k = 0; k <= N; k++) {
        if (nbx[k])
            d_ocp_qp_set_idxbx(k, h->idxbx + k * nx, &h->qp);
        if (nbu[k])
            d_ocp_qp_set_idxbu(k, h->idxbu + k * nu, &h->qp);
    }
    free(dims);
    return h;
fail:
    free(dims);
    plc_qp_free(h);
    return NULL;
}

/* Bounds of the n entries idx (all of them for idx NULL): clamped copies in lo_out/hi_out,
 * widened by `widen` where lo < hi, masks 1 where finite. */
static void bounds(int n, const int *idx, const double *lo, const double *hi, double widen_by,
                   double *lo_out, double *hi_out, double *lo_mask, double *hi_mask)
{
    for (int i = 0; i < n; i++) {
        int j = idx ? idx[i] : i;
        int fl = lo[j] > -PLC_BIG, fh = hi[j] < PLC_BIG;
        double widen = lo[j] < hi[j] ? widen_by : 0.0;
        lo_out[i] = fl ? lo[j] - widen : -PLC_BIG;
        hi_out[i] = fh ? hi[j] + widen : PLC_BIG;
        lo_mask[i] = fl;
        hi_mask[i] = fh;
    }
}

/* The dimensions the IPM solves (the condensed ones with n2 > 0) and its solution. */
static struct d_ocp_qp_dim *ipm_dim(plc_qp *h) { return h->n2 ? &h->dim2 : &h->dim; }
static struct d_ocp_qp_sol *ipm_sol(plc_qp *h) { return h->n2 ? &h->sol2 : &h->sol; }

/* Inequality multipliers (or slacks) of stage k of the IPM's QP: both sides of every box,
 * row and soft constraint. */
static int n_ineq(const struct d_ocp_qp_dim *d, int k)
{
    return 2 * (d->nb[k] + d->ng[k] + d->ns[k]);
}

/* Doubles of a warm-start buffer: a flag (1: it holds a solution), then the multipliers
 * and the slacks of every inequality of the IPM's QP. */
int plc_qp_warm_size(plc_qp *h)
{
    const struct d_ocp_qp_dim *d = ipm_dim(h);
    int n = 0;
    for (int k = 0; k <= d->N; k++)
        n += n_ineq(d, k);
    return 1 + 2 * n;
}

/* Copy the IPM's multipliers and slacks into `warm` (to_sol 0), or from it into the
 * IPM's solution with its primal and equality multipliers set to 0 (to_sol 1). */
static void warm_copy(plc_qp *h, double *warm, int to_sol)
{
    const struct d_ocp_qp_dim *d = ipm_dim(h);
    struct d_ocp_qp_sol *sol = ipm_sol(h);
    double *pos = warm + 1;
    for (int k = 0; k <= d->N; k++) {
        int nc = n_ineq(d, k);
        if (to_sol) {
            blasfeo_pack_dvec(nc, pos, 1, sol->lam + k, 0);
            blasfeo_pack_dvec(nc, pos + nc, 1, sol->t + k, 0);
            blasfeo_dvecse(d->nu[k] + d->nx[k] + 2 * d->ns[k], 0.0, sol->ux + k, 0);
            if (k < d->N)
                blasfeo_dvecse(d->nx[k + 1], 0.0, sol->pi + k, 0);
        } else {
            blasfeo_unpack_dvec(nc, sol->lam + k, 0, pos, 1);
            blasfeo_unpack_dvec(nc, sol->t + k, 0, pos + nc, 1);
        }
        pos += 2 * nc;
    }
}

/* Solve the QP whose stage records are in `blocks` ((N + 1) records, plc_qp_stage_size
 * doubles each). Writes the step of every variable, stage after stage ([u_k; x_k], x_0
 * left out: sum over k of nu_k + nx_k doubles) to `step`, and to `out`: [largest
 * |multiplier| of a box or general row, IPM iterations, max stationarity residual, max
 * equality residual, max inequality residual, max complementarity residual]. Every finite
 * box bound that is not an equality (lo < hi) is widened by `widen` (0: the QP as given).
 * `warm` (NULL: a cold start) is a warm-start buffer of plc_qp_warm_size doubles: used if
 * its flag is set, and left holding this solve's multipliers and slacks if it converges
 * (its flag cleared if not). `tol_comp` > 0 is the complementarity tolerance of this
 * solve and those after it (the other tolerances stay those of plc_qp_create); 0 keeps the
 * last one. Returns HPIPM's status (0: converged; 1: iteration limit; 2: minimum step
 * length; 3: NaN). */
int plc_qp_solve(plc_qp *h, const double *blocks, double widen, double *step, double *out,
                 double *warm, double tol_comp)
{
    if (tol_comp > 0.0 && tol_comp != h->tol_comp) {
        d_ocp_qp_ipm_arg_set_tol_comp(&tol_comp, &h->arg);
        h->tol_comp = tol_comp;
    }
    int N = h->N, nx = h->nx, nu = h->nu, ng = h->ng;
    double *lo = h->scratch, *hi = lo + (nx + nu + ng + 1);
    double *lom = hi + (nx + nu + ng + 1), *him = lom + (nx + nu + ng + 1);
    for (int k = 0; k <= N; k++) {
        stage_record s = record(h, blocks, k);
        const double *A = s.A, *B = s.B, *b = s.b, *Q = s.Q, *S = s.S, *R = s.R, *q = s.q;
        const double *rr = s.r, *C = s.C, *D = s.D, *lg = s.lg, *ug = s.ug;
        const double *lbx = s.lbx, *ubx = s.ubx, *lbu = s.lbu, *ubu = s.ubu;
        int has_x = k > 0, has_u = k < N;
        if (has_u) {
            if (has_x)
                d_ocp_qp_set_A(k, (double *)A, &h->qp);
            d_ocp_qp_set_B(k, (double *)B, &h->qp);
            d_ocp_qp_set_b(k, (double *)b, &h->qp);
            d_ocp_qp_set_R(k, (double *)R, &h->qp);
            d_ocp_qp_set_r(k, (double *)rr, &h->qp);
            if (has_x)
                d_ocp_qp_set_C(k, (double *)C, &h->qp);
            d_ocp_qp_set_D(k, (double *)D, &h->qp);
            bounds(ng, NULL, lg, ug, 0.0, lo, hi, lom, him);
            d_ocp_qp_set_lg(k, lo, &h->qp);
            d_ocp_qp_set_ug(k, hi, &h->qp);
            d_ocp_qp_set_lg_mask(k, lom, &h->qp);
            d_ocp_qp_set_ug_mask(k, him, &h->qp);
            if (h->nbu[k]) {
                bounds(h->nbu[k], h->idxbu + k * nu, lbu, ubu, widen, lo, hi, lom, him);
                d_ocp_qp_set_lbu(k, lo, &h->qp);
                d_ocp_qp_set_ubu(k, hi, &h->qp);
                d_ocp_qp_set_lbu_mask(k, lom, &h->qp);
                d_ocp_qp_set_ubu_mask(k, him, &h->qp);
            }
        }
        if (has_x) {
            d_ocp_qp_set_Q(k, (double *)Q, &h->qp);
            d_ocp_qp_set_q(k, (double *)q, &h->qp);
            if (has_u)
                d_ocp_qp_set_S(k, (double *)S, &h->qp);
            if (h->nbx[k]) {
                bounds(h->nbx[k], h->idxbx + k * nx, lbx, ubx, widen, lo, hi, lom, him);
                d_ocp_qp_set_lbx(k, lo, &h->qp);
                d_ocp_qp_set_ubx(k, hi, &h->qp);
                d_ocp_qp_set_lbx_mask(k, lom, &h->qp);
                d_ocp_qp_set_ubx_mask(k, him, &h->qp);
            }
        }
    }
    struct d_ocp_qp *sqp = &h->qp;
    struct d_ocp_qp_sol *ssol = ipm_sol(h);
    if (h->n2) {
        d_part_cond_qp_cond(&h->qp, &h->qp2, &h->cond_arg, &h->cond_ws);
        sqp = &h->qp2;
    }
    int warm_start = warm != NULL && warm[0] > 0.0, cold = 0, status, iter, iter_warm = 0;
    if (warm_start) {
        warm_copy(h, warm, 1);
        d_ocp_qp_ipm_arg_set_warm_start(&(int){2}, &h->arg);
    }
    d_ocp_qp_ipm_solve(sqp, ssol, &h->arg, &h->ws);
    d_ocp_qp_ipm_get_status(&h->ws, &status);
    if (warm_start) {
        d_ocp_qp_ipm_arg_set_warm_start(&cold, &h->arg);
        if (status != 0) { /* not from there: from the cold start, as without a buffer */
            d_ocp_qp_ipm_get_iter(&h->ws, &iter_warm);
            d_ocp_qp_ipm_solve(sqp, ssol, &h->arg, &h->ws);
            d_ocp_qp_ipm_get_status(&h->ws, &status);
        }
    }
    if (warm != NULL) {
        warm[0] = status == 0;
        if (status == 0)
            warm_copy(h, warm, 0);
    }
    if (h->n2)
        d_part_cond_qp_expand_sol(&h->qp, &h->qp2, &h->sol2, &h->sol, &h->cond_arg,
                                  &h->cond_ws);
    d_ocp_qp_ipm_get_iter(&h->ws, &iter);
    iter += iter_warm;
    double lam_max = 0.0;
    double *pos = step;
    for (int k = 0; k <= N; k++) {
        int has_x = k > 0, has_u = k < N;
        if (has_u) {
            d_ocp_qp_sol_get_u(k, &h->sol, pos);
            pos += nu;
        }
        if (has_x) {
            d_ocp_qp_sol_get_x(k, &h->sol, pos);
            pos += nx;
        }
        int nb = h->nbu[k] + h->nbx[k];
        d_ocp_qp_sol_get_lam_lb(k, &h->sol, lo);
        d_ocp_qp_sol_get_lam_ub(k, &h->sol, hi);
        for (int i = 0; i < nb; i++) {
            double d = fabs(hi[i] - lo[i]);
            if (d > lam_max)
                lam_max = d;
        }
        if (has_u && ng) {
            d_ocp_qp_sol_get_lam_lg(k, &h->sol, lo);
            d_ocp_qp_sol_get_lam_ug(k, &h->sol, hi);
            for (int i = 0; i < ng; i++) {
                double d = fabs(hi[i] - lo[i]);
                if (d > lam_max)
                    lam_max = d;
            }
        }
    }
    out[0] = lam_max;
    out[1] = iter;
    d_ocp_qp_ipm_get_max_res_stat(&h->ws, out + 2);
    d_ocp_qp_ipm_get_max_res_eq(&h->ws, out + 3);
    d_ocp_qp_ipm_get_max_res_ineq(&h->ws, out + 4);
    d_ocp_qp_ipm_get_max_res_comp(&h->ws, out + 5);
    return status;
}

/* The box bounds of stage k from its record: lo, hi of its nbu boxed inputs, then of its
 * nbx boxed states. */
static void stage_box_bounds(const plc_qp *h, int k, const stage_record *r, double *lo,
                             double *hi)
{
    const int *iu = h->idxbu + k * h->nu, *ix = h->idxbx + k * h->nx;
    for (int i = 0; i < h->nbu[k]; i++) {
        lo[i] = r->lbu[iu[i]];
        hi[i] = r->ubu[iu[i]];
    }
    for (int i = 0; i < h->nbx[k]; i++) {
        lo[h->nbu[k] + i] = r->lbx[ix[i]];
        hi[h->nbu[k] + i] = r->ubx[ix[i]];
    }
}

/* Stage k's inequality multipliers in the last solution, divided by `scale`: L, U (box:
 * lower, upper; inputs first, then states, as stage_box_bounds orders them) and GL, GU
 * (rows), those of a side that is absent (masked out) set to 0. */
static void stage_multipliers(plc_qp *h, int k, const double *lo, const double *hi,
                              const double *lg, const double *ug, double scale,
                              double *L, double *U, double *GL, double *GU)
{
    int nb = h->nbu[k] + h->nbx[k], ng = k < h->N ? h->ng : 0;
    d_ocp_qp_sol_get_lam_lb(k, &h->sol, L);
    d_ocp_qp_sol_get_lam_ub(k, &h->sol, U);
    for (int i = 0; i < nb; i++) {
        L[i] = lo[i] > -PLC_BIG ? L[i] / scale : 0.0;
        U[i] = hi[i] < PLC_BIG ? U[i] / scale : 0.0;
    }
    if (ng) {
        d_ocp_qp_sol_get_lam_lg(k, &h->sol, GL);
        d_ocp_qp_sol_get_lam_ug(k, &h->sol, GU);
        for (int i = 0; i < ng; i++) {
            GL[i] = lg[i] > -PLC_BIG ? GL[i] / scale : 0.0;
            GU[i] = ug[i] < PLC_BIG ? GU[i] / scale : 0.0;
        }
    }
}

/* Whether the QP of the last solve (its stage records `blocks`, as given to plc_qp_solve)
 * is infeasible even with every box bound that is not an equality widened by `widen` and
 * every constraint, box, row and dynamics, relaxed by `delta` more, for a solution whose
 * free variables stay within PLC_BIG. Returns the certificate's value per unit of its
 * multipliers: negative proves it (the QP has no such solution); 1 where the last solve
 * left no multipliers to build it from.
 *
 * The certificate (Farkas' lemma): multipliers y >= 0 of the inequalities G z <= h, with
 * the dynamics as two of them each, such that G'y = 0 and h'y < 0. It takes the last
 * iterate's inequality multipliers, scaled to at most 1, and solves G'y = 0 for the rest:
 * the dynamics multipliers pi_{k-1} = A_k' pi_k - rho_k stage by stage backwards, where
 * rho_k is what the inequalities give the states x_k; what is left on an input is moved
 * onto its box multipliers, or, where the input has no bound on that side, bounded by
 * PLC_BIG times it. */
double plc_qp_infeasibility(plc_qp *h, const double *blocks, double widen, double delta)
{
    int N = h->N, nx = h->nx, nu = h->nu, ng = h->ng, m = nx + nu;
    /* L, U, lo, hi (m each), GL, GU (ng each), pi, pi_prev (nx each), rho (nu): within
     * SCRATCH_PER * (nx + nu + ng + 1) */
    double *L = h->scratch, *U = L + m, *GL = U + m, *GU = GL + ng, *lo = GU + ng;
    double *hi = lo + m, *pi = hi + m, *pi_prev = pi + nx, *rho = pi_prev + nx;
    double scale = 0.0;
    for (int k = 0; k <= N; k++) {
        stage_record r = record(h, blocks, k);
        int nb = h->nbu[k] + h->nbx[k], ngk = k < N ? ng : 0;
        stage_box_bounds(h, k, &r, lo, hi);
        stage_multipliers(h, k, lo, hi, r.lg, r.ug, 1.0, L, U, GL, GU);
        for (int i = 0; i < nb; i++)
            scale = fmax(scale, fmax(L[i], U[i]));
        for (int i = 0; i < ngk; i++)
            scale = fmax(scale, fmax(GL[i], GU[i]));
    }
    if (!(scale > 0.0) || !isfinite(scale))
        return 1.0;
    double value = 0.0, norm = 0.0;
    for (int i = 0; i < nx; i++)
        pi[i] = 0.0; /* pi_N: no dynamics after stage N */
    for (int k = N; k >= 0; k--) {
        stage_record r = record(h, blocks, k);
        const double *A = r.A, *B = r.B, *b = r.b, *C = r.C, *D = r.D, *lg = r.lg, *ug = r.ug;
        int nbu = h->nbu[k], nbx = h->nbx[k], nb = nbu + nbx, ngk = k < N ? ng : 0;
        const int *iu = h->idxbu + k * nu, *ix = h->idxbx + k * nx;
        stage_box_bounds(h, k, &r, lo, hi);
        stage_multipliers(h, k, lo, hi, lg, ug, scale, L, U, GL, GU);
        if (k < N) {
            /* the inputs: rho = (U - L) + D'(GU - GL) - B' pi_k, moved onto the boxes */
            for (int j = 0; j < nu; j++) {
                double s = 0.0;
                for (int i = 0; i < nx; i++)
                    s -= B[i + j * nx] * pi[i];
                for (int i = 0; i < ngk; i++)
                    s += D[i + j * ng] * (GU[i] - GL[i]);
                rho[j] = s;
            }
            for (int i = 0; i < nbu; i++)
                rho[iu[i]] += U[i] - L[i];
            for (int j = 0; j < nu; j++) {
                int i = 0;
                while (i < nbu && iu[i] != j)
                    i++;
                if (rho[j] > 0.0 && i < nbu && lo[i] > -PLC_BIG)
                    L[i] += rho[j];
                else if (rho[j] < 0.0 && i < nbu && hi[i] < PLC_BIG)
                    U[i] -= rho[j];
                else
                    value += PLC_BIG * fabs(rho[j]);
            }
            for (int i = 0; i < nx; i++) {
                value += pi[i] * b[i];
                norm += fabs(pi[i]);
            }
        }
        if (k > 0) {
            /* the states: pi_{k-1} = A_k' pi_k - rho_k (no A at k = N) */
            for (int j = 0; j < nx; j++) {
                double s = 0.0;
                if (k < N)
                    for (int i = 0; i < nx; i++)
                        s += A[i + j * nx] * pi[i];
                for (int i = 0; i < ngk; i++)
                    s -= C[i + j * ng] * (GU[i] - GL[i]);
                pi_prev[j] = s;
            }
            for (int i = 0; i < nbx; i++)
                pi_prev[ix[i]] -= U[nbu + i] - L[nbu + i];
            for (int i = 0; i < nx; i++)
                pi[i] = pi_prev[i];
        }
        for (int i = 0; i < nb; i++) {
            double w = lo[i] < hi[i] ? widen : 0.0;
            if (U[i] > 0.0)
                value += U[i] * (hi[i] + w);
            if (L[i] > 0.0)
                value -= L[i] * (lo[i] - w);
            norm += U[i] + L[i];
        }
        for (int i = 0; i < ngk; i++) {
            if (GU[i] > 0.0)
                value += GU[i] * ug[i];
            if (GL[i] > 0.0)
                value -= GL[i] * lg[i];
            norm += GU[i] + GL[i];
        }
    }
    double v = (value + delta * norm) / norm;
    /* a value that is not a number (multipliers that were not) proves nothing */
    return norm > 0.0 && isfinite(v) ? v : 1.0;
}
