/* Compiled quasi-steady aerodynamics and wing drive for mjhover.
 *
 * The same maths as mjhover/physics/aero.py, mjhover/insect/kinematics.py and the numpy drive and handler
 * (mjhover/physics/drive.py, mjhover/physics/handler.py) (the numpy version is the readable reference; tests
 * hold the two to 1e-12), installed directly as mjcb_passive / mjcb_control. Units mm, mg, ms.
 * The interface to Python (the registration struct, the exported functions, the interface
 * version) is declared in _qsaero.h; the branch-free elementary functions are in
 * _qsaero_kernels.h. mjhover/physics/native.py maps each exported function to its numpy twin and
 * names the deliberate differences.
 *
 * Models are registered in a fixed table keyed by their mjModel pointer and checked by a
 * signature (see Signature): the callbacks dispatch on it and do nothing for a model that is
 * not registered, and refuse one that carries an attachment stamp but is not registered (a
 * copy of an attached model, which would otherwise fly with no air loads and no drive).
 * Working memory is on the
 * stack or per thread (the prescribed-motion cache), the only shared state is the read-only
 * table, so the callbacks are re-entrant and thread-safe (multi-threaded mujoco.rollout,
 * mujoco.batch). Registration takes a lock. The cycle mean starts threads of its own, one per
 * mjData it is given, and sums their phases in order (see mjh_cycle_mean).
 *
 * Kinematic parameters are read from d->userdata (layout of kinematics.py): the old and the
 * new parameters, per wing (left, right) stroke amplitude, mean stroke, alpha_down, alpha_up
 * (rad), rotation fraction, rotation timing; then the switch time. The joint angles blend from
 * old to new over one period after the switch.
 */
#include <math.h>
#include <pthread.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include <mujoco/mujoco.h>

#include "_qsaero.h"
#include "_qsaero_kernels.h"

#define MAXSTRIP (MJH_MAXSTRIP + 4)   /* a wing's strips, and 4 more: padding to a multiple of 4 */
#define MAXENTRY MJH_MAXENTRY
#define NPARAM MJH_NPARAM
#define UD_OLD 0
#define UD_NEW (2 * NPARAM)
#define UD_SWITCH (4 * NPARAM)
#define TWO_PI 6.283185307179586

/* The strip loop is compiled for x86-64-v4 (AVX-512) and x86-64-v3 (AVX2, FMA) besides the
 * baseline, and the widest the CPU runs is picked at load time (GCC function multi-
 * versioning, ELF/x86-64 only). The build allows floating-point contraction (setup.py), so
 * the versions with FMA fuse multiply-adds and the baseline does not. v3 and v4 give the same
 * bits; the baseline differs from them by rounding, which the cancellation in f_x = L v_n -
 * D v_c can make a few hundred ulp of a wrench, and every version is within 1e-13 of the
 * numpy reference. Each version is deterministic, threaded or not. */
#if defined(MJH_SIMD_CLONES)
/* set by the build */
#elif defined(__GNUC__) && __GNUC__ >= 11 && !defined(__clang__) && defined(__x86_64__) && \
    defined(__ELF__)
#define MJH_RUNTIME_VERSIONS 1
#define MJH_SIMD_CLONES \
  __attribute__((target_clones("default", "arch=x86-64-v3", "arch=x86-64-v4")))
#else
#define MJH_SIMD_CLONES
#endif

/* What an entry relies on in its model, read at registration and compared at every lookup,
 * so that a different model at a recycled address is not registered: the sizes the entry's
 * indices and its view of d->M depend on (none of them changes after compiling), the size of
 * the model's buffer, and the attachment stamp attach() wrote into the mjhover marker (a
 * random nonzero number per attachment; a model compiled since, even of the same insect, has
 * 0). Fields a user may change on a live model (timestep, masses, options) are left out: the
 * callbacks read them from m at every call. */
typedef struct {
  mjtSize nq, nv, nu, nbody, njnt, ngeom, nuserdata, nM, nbuffer;
  mjtSize stamp_adr;          /* numeric_data address of the stamp; -1: m has no marker */
  mjtNum stamp;
} Signature;

typedef struct {
  const mjModel* m;
  Signature sig;
  unsigned long long generation;   /* the registration's id: distinct for every registration */
  int body_id, wing_id[2];
  int wing_qpos[2][3], wing_dof[2][3], wing_act[2][3];
  int nbody, body_dofs[MJH_MAXBODYDOF], nwing, wing_dofs[MJH_NWINGDOF];
  int nstrip, coeff, rotational, added_mass, aero_on;
  int inflow_act, inflow_adr;   /* the inflow state's actuator and activation address, or -1 */
  int lag;                      /* whether the Wagner lag's states exist */
  int lag_act[2][2], lag_adr[2][2];   /* per wing and term, their actuators and activations */
  int root_body;   /* the body is a child of the world and its dofs are body_dofs */
  /* The drive's view of the sparse inertia d->M (lower triangle by rows, as mj_mulM reads
   * it): each body dof's row starts with the body columns, in body_dofs order (bb_row: its
   * address), as does each wing dof's row (bw_row); the wing-wing nonzeros are listed, with
   * their row and column index in wing_dofs. Registration checks this layout. */
  int bb_row[6], bw_row[6];
  int n_ww, ww_k[21], ww_i[21], ww_j[21];
  double width, rho, ct, cd0, cd90, c_rot, lift_scale, drag_scale, eps_lift, eps_rot, period,
      beta, bandwidth;
  double stroke_plane[9];      /* rotation by beta about the body y axis */
  double disc_area, disc_radius, hover_inflow, disc_normal[3];   /* the inflow's disc */
  /* the Wagner lag's reference section (r_2, c_bar, U) and the moments of the strips' shares
   * of its deficit, w = c / c_bar, per wing: sum w, w y, w y^2, w x_cp, w x_cp y */
  double lag_y, lag_chord, lag_U;
  double lag_s0, lag_s1[2], lag_s2, lag_x0, lag_x1[2];
  /* strip added mass m_a = pi/4 rho c^2 width and its moments over the half-chord points
   * (x, y) of each wing: sum m_a x, m_a y, m_a x^2, m_a x y, m_a y^2 */
  double am_x[2], am_y[2], am_xx[2], am_xy[2], am_yy[2];
  /* Both wings' strips side by side for the strip loop: left at [0, n), right at
   * [stride, stride + n), stride = n rounded up to 4, zeros between (strips of no area). */
  int stride;
  double strip_y[2 * MAXSTRIP], strip_x_cp[2 * MAXSTRIP];
  double q_coeff[2 * MAXSTRIP];    /* 1/2 rho c width: dynamic pressure times area / |v|^2 */
  double rot_coeff[2 * MAXSTRIP];  /* C_rot rho c^2 width */
} Entry;

static Entry table[MAXENTRY];
/* the model of each slot in use (NULL when free), apart from the 20 kB entries, so that a
 * lookup scans one short array */
static const mjModel* volatile slot_model[MAXENTRY];
static volatile int nslots = 0;   /* one past the highest slot ever used */
static pthread_mutex_t lock = PTHREAD_MUTEX_INITIALIZER;

/* joint axes (stroke, deviation, pitch) per wing, as in kinematics.JOINT_AXES: the axis is
 * AXIS_SIGN * e_AXIS_INDEX, left {-z, +x, -y}, right {+z, -x, -y} */
static const int AXIS_INDEX[2][3] = {{2, 0, 1}, {2, 0, 1}};
static const double AXIS_SIGN[2][3] = {{-1, 1, -1}, {1, -1, -1}};

/* rotation by an angle (given by its cosine c and sine s) about the unit axis a */
static void axis_rotation(const double a[3], double c, double s, double R[9]) {
  double x = a[0], y = a[1], z = a[2], C = 1 - c;
  R[0] = c + x * x * C;     R[1] = x * y * C - z * s; R[2] = x * z * C + y * s;
  R[3] = y * x * C + z * s; R[4] = c + y * y * C;     R[5] = y * z * C - x * s;
  R[6] = z * x * C - y * s; R[7] = z * y * C + x * s; R[8] = c + z * z * C;
}

int mjh_interface_version(void) { return MJH_INTERFACE_VERSION; }
int mjh_nparam(void) { return MJH_NPARAM; }
int mjh_registration_size(void) { return (int)sizeof(mjhRegistration); }

/* numeric_data address of m's attachment stamp, or -1 if m has no mjhover marker */
static mjtSize stamp_address(const mjModel* m) {
  if (m->nnumeric == 0) return -1;
  int id = mj_name2id(m, mjOBJ_NUMERIC, MJH_MARKER);
  if (id < 0 || m->numeric_size[id] < 2) return -1;
  return (mjtSize)m->numeric_adr[id] + 1;
}

static void signature(const mjModel* m, Signature* s) {
  s->nq = m->nq; s->nv = m->nv; s->nu = m->nu; s->nbody = m->nbody; s->njnt = m->njnt;
  s->ngeom = m->ngeom; s->nuserdata = m->nuserdata; s->nM = m->nM; s->nbuffer = m->nbuffer;
  s->stamp_adr = stamp_address(m);
  s->stamp = s->stamp_adr >= 0 ? m->numeric_data[s->stamp_adr] : 0;
}

static int same_signature(const Signature* s, const mjModel* m) {
  if (m->nq != s->nq || m->nv != s->nv || m->nu != s->nu || m->nbody != s->nbody ||
      m->njnt != s->njnt || m->ngeom != s->ngeom || m->nuserdata != s->nuserdata ||
      m->nM != s->nM || m->nbuffer != s->nbuffer) {
    return 0;
  }
  if (s->stamp_adr < 0) return 1;
  return m->nnumericdata > s->stamp_adr && m->numeric_data[s->stamp_adr] == s->stamp;
}

/* m's entry, or NULL: m's pointer is not in the table, or the entry there is another
 * model's (a stale entry at a recycled address) */
static const Entry* lookup(const mjModel* m) {
  int n = nslots;
  for (int i = 0; i < n; i++) {
    if (slot_model[i] == m) return same_signature(&table[i].sig, m) ? &table[i] : NULL;
  }
  return NULL;
}

int mjh_registered(const mjModel* m) { return lookup(m) != NULL; }

/* A callback met a model that is not registered. One that carries a nonzero attachment stamp
 * was made from an attached model (copy.deepcopy, pickle, mj_copyModel, a saved binary) or was
 * detached (env.close()): stepping it would fly without air loads or drive, so it is refused.
 * A model being compiled has stamp 0 (the MJCF's), so the compiler's own calls pass. */
static void refuse_attached_copy(const mjModel* m) {
  mjtSize adr = stamp_address(m);
  if (adr < 0 || m->numeric_data[adr] == 0) return;
  mju_error("mjhover: this insect model is not attached (a copy of an attached model, such "
            "as copy.deepcopy or pickle make, or the model of a closed environment): attach "
            "it with mjhover.physics.handler.attach, or step the original");
}

/* The registration's counts and indices are checked against m (and the drive's layout of
 * m's inertia, see bb_row); returns the slot, or -1 when they are out of range, m is not
 * one the drive can drive, or the table is full. */
int mjh_register(const mjModel* m, const mjhRegistration* reg, unsigned long long* id) {
  Entry e;
  memset(&e, 0, sizeof(e));
  e.m = m;
  signature(m, &e.sig);
  e.body_id = reg->body_id;
  memcpy(e.wing_id, reg->wing_id, sizeof(e.wing_id));
  memcpy(e.wing_qpos, reg->wing_qpos, sizeof(e.wing_qpos));
  memcpy(e.wing_dof, reg->wing_dof, sizeof(e.wing_dof));
  memcpy(e.wing_act, reg->wing_act, sizeof(e.wing_act));
  if (m->nv > 12) return MJH_REFUSED;   /* the drive's dense scratch matrices hold nv <= 12 */
  if (m->nuserdata < UD_SWITCH + 1) return MJH_REFUSED;
  if (e.body_id < 1 || e.body_id >= m->nbody) return MJH_REFUSED;
  for (int s = 0; s < 2; s++) {
    if (e.wing_id[s] < 1 || e.wing_id[s] >= m->nbody) return MJH_REFUSED;
    for (int j = 0; j < 3; j++) {
      if (e.wing_qpos[s][j] < 0 || e.wing_qpos[s][j] >= m->nq) return MJH_REFUSED;
      if (e.wing_dof[s][j] < 0 || e.wing_dof[s][j] >= m->nv) return MJH_REFUSED;
      if (e.wing_act[s][j] < 0 || e.wing_act[s][j] >= m->nu) return MJH_REFUSED;
    }
  }
  e.nbody = reg->nbody_dofs;
  if (e.nbody < 1 || e.nbody > MJH_MAXBODYDOF) return MJH_REFUSED;
  for (int i = 0; i < e.nbody; i++) e.body_dofs[i] = reg->body_dofs[i];
  e.nwing = reg->nwing_dofs;
  if (e.nwing != MJH_NWINGDOF) return MJH_REFUSED;
  for (int i = 0; i < e.nwing; i++) e.wing_dofs[i] = reg->wing_dofs[i];
  int dof_body[12], dof_wing[12];   /* per dof: its index in body_dofs / wing_dofs, or -1 */
  for (int i = 0; i < m->nv; i++) dof_body[i] = dof_wing[i] = -1;
  for (int i = 0; i < e.nbody; i++) {   /* distinct dofs, each body or wing */
    int dof = e.body_dofs[i];
    if (dof < 0 || dof >= m->nv || dof_body[dof] >= 0) return MJH_REFUSED;
    dof_body[dof] = i;
  }
  for (int i = 0; i < e.nwing; i++) {
    int dof = e.wing_dofs[i];
    if (dof < 0 || dof >= m->nv || dof_body[dof] >= 0 || dof_wing[dof] >= 0) return MJH_REFUSED;
    dof_wing[dof] = i;
  }
  for (int row = 0; row < m->nv; row++) {
    if ((dof_body[row] < 0) == (dof_wing[row] < 0)) return MJH_REFUSED;   /* the drive knows no other */
    int adr = m->M_rowadr[row], nnz = m->M_rownnz[row], rb = dof_body[row], rw = dof_wing[row];
    int body_cols = rb >= 0 ? rb + 1 : e.nbody;   /* body columns the row starts with */
    if (nnz < body_cols || (rb >= 0 && nnz != body_cols)) return MJH_REFUSED;
    for (int j = 0; j < body_cols; j++) {
      if (m->M_colind[adr + j] != e.body_dofs[j]) return MJH_REFUSED;
    }
    if (rb >= 0) {
      e.bb_row[rb] = adr;
      continue;
    }
    e.bw_row[rw] = adr;
    for (int nz = adr + body_cols; nz < adr + nnz; nz++) {
      int cw = dof_wing[m->M_colind[nz]];
      if (cw < 0 || e.n_ww == 21) return MJH_REFUSED;
      e.ww_k[e.n_ww] = nz; e.ww_i[e.n_ww] = rw; e.ww_j[e.n_ww] = cw; e.n_ww++;
    }
  }
  e.root_body = m->body_parentid[e.body_id] == 0 && m->body_dofnum[e.body_id] == e.nbody;
  for (int i = 0; i < e.nbody; i++) {
    e.root_body = e.root_body && m->body_dofadr[e.body_id] + i == e.body_dofs[i];
  }
  e.nstrip = reg->nstrip;
  if (e.nstrip < 1 || e.nstrip > MJH_MAXSTRIP) return MJH_REFUSED;
  e.coeff = reg->coefficients;
  e.rotational = reg->rotational_force;
  e.added_mass = reg->added_mass;
  e.aero_on = reg->aerodynamics;
  e.inflow_act = reg->inflow_act;
  e.inflow_adr = -1;
  if (e.inflow_act >= 0) {   /* a filter actuator with one activation, not a wing motor's */
    if (e.inflow_act >= m->nu || m->actuator_dyntype[e.inflow_act] != mjDYN_FILTER ||
        m->actuator_actnum[e.inflow_act] != 1) return MJH_REFUSED;
    for (int s = 0; s < 2; s++) {
      for (int j = 0; j < 3; j++) {
        if (e.wing_act[s][j] == e.inflow_act) return MJH_REFUSED;
      }
    }
    if (!(reg->disc_area > 0) || !(reg->hover_inflow > 0) || !(reg->disc_radius > 0)) {
      return MJH_REFUSED;
    }
    e.inflow_adr = m->actuator_actadr[e.inflow_act];
  }
  e.lag = 0;
  for (int s = 0; s < 2; s++) {
    for (int t = 0; t < 2; t++) {
      e.lag_act[s][t] = reg->lag_act[s][t];
      e.lag_adr[s][t] = -1;
      e.lag += reg->lag_act[s][t] >= 0;
    }
  }
  if (e.lag != 0 && e.lag != 4) return MJH_REFUSED;   /* all four or none */
  e.lag = e.lag == 4;
  if (e.lag) {   /* four distinct filter actuators with one activation each, no motor's */
    for (int s = 0; s < 2; s++) {
      for (int t = 0; t < 2; t++) {
        int a = e.lag_act[s][t];
        if (a >= m->nu || m->actuator_dyntype[a] != mjDYN_FILTER ||
            m->actuator_actnum[a] != 1 || a == e.inflow_act) return MJH_REFUSED;
        for (int j = 0; j < 6; j++) {
          if (e.wing_act[j / 3][j % 3] == a) return MJH_REFUSED;
        }
        for (int o = 0; o < 4; o++) {
          if (o != 2 * s + t && e.lag_act[o / 2][o % 2] == a) return MJH_REFUSED;
        }
        e.lag_adr[s][t] = m->actuator_actadr[a];
      }
    }
    if (!(reg->lag_mean_chord > 0) || !(reg->lag_reference_velocity > 0) ||
        !(reg->lag_reference_radius > 0)) return MJH_REFUSED;
  }
  e.lag_y = reg->lag_reference_radius; e.lag_chord = reg->lag_mean_chord;
  e.lag_U = reg->lag_reference_velocity;
  e.disc_area = reg->disc_area; e.disc_radius = reg->disc_radius;
  e.hover_inflow = reg->hover_inflow;
  memcpy(e.disc_normal, reg->disc_normal, sizeof(e.disc_normal));
  e.width = reg->strip_width; e.rho = reg->air_density;
  e.ct = reg->c_t; e.cd0 = reg->c_d0; e.cd90 = reg->c_d90; e.c_rot = reg->c_rot;
  e.lift_scale = reg->lift_scale; e.drag_scale = reg->drag_scale;
  e.eps_lift = reg->eps_lift; e.eps_rot = reg->eps_rot_velocity;
  e.period = reg->period; e.beta = reg->stroke_plane_angle;
  e.bandwidth = reg->drive_bandwidth_steps;
  /* the strip geometry, read straight into what the callbacks use */
  int n = e.nstrip;
  const double* span_y[2] = {reg->span_y[0], reg->span_y[1]};
  const double *chord = reg->chord, *x_cp = reg->x_cp, *x_half = reg->x_half_chord;
  static const double yaxis[3] = {0, 1, 0};
  axis_rotation(yaxis, cos(e.beta), sin(e.beta), e.stroke_plane);
  e.stride = (n + 3) / 4 * 4;
  for (int side = 0; side < 2; side++) {
    for (int i = 0; i < n; i++) {
      double c = chord[i], x = x_half[i], y = span_y[side][i];
      double m_a = 0.25 * M_PI * e.rho * c * c * e.width;
      e.am_x[side] += m_a * x; e.am_y[side] += m_a * y;
      e.am_xx[side] += m_a * x * x; e.am_xy[side] += m_a * x * y; e.am_yy[side] += m_a * y * y;
      int j = side * e.stride + i;
      e.strip_y[j] = y;
      e.strip_x_cp[j] = x_cp[i];
      e.q_coeff[j] = 0.5 * e.rho * c * e.width;
      e.rot_coeff[j] = e.c_rot * e.rho * c * c * e.width;
      if (e.lag) {
        double w = c / e.lag_chord;
        if (side == 0) { e.lag_s0 += w; e.lag_s2 += w * y * y; e.lag_x0 += w * x_cp[i]; }
        e.lag_s1[side] += w * y;
        e.lag_x1[side] += w * x_cp[i] * y;
      }
    }
  }

  pthread_mutex_lock(&lock);
  static unsigned long long registrations = 0;
  e.generation = ++registrations;
  int slot = -1;
  for (int i = 0; i < MAXENTRY; i++) {        /* re-registering a model replaces it */
    if (slot_model[i] == m) { slot = i; break; }
  }
  for (int i = 0; slot < 0 && i < MAXENTRY; i++) {
    if (!slot_model[i]) slot = i;
  }
  if (slot >= 0) {
    slot_model[slot] = NULL;
    __sync_synchronize();
    table[slot] = e;
    __sync_synchronize();
    slot_model[slot] = m;
    if (slot >= nslots) nslots = slot + 1;
    if (id) *id = e.generation;
  }
  pthread_mutex_unlock(&lock);
  return slot >= 0 ? slot : MJH_TABLE_FULL;
}

void mjh_unregister(const mjModel* m, unsigned long long id) {
  pthread_mutex_lock(&lock);
  for (int i = 0; i < MAXENTRY; i++) {
    if (slot_model[i] == m && (id == 0 || table[i].generation == id)) slot_model[i] = NULL;
  }
  pthread_mutex_unlock(&lock);
}

int mjh_table_capacity(void) { return MAXENTRY; }

int mjh_table_used(void) {
  int used = 0;
  for (int i = 0; i < MAXENTRY; i++) used += slot_model[i] != NULL;
  return used;
}

/* ---- kinematics (kinematics.py) ------------------------------------------------------ */

static void stroke_angle(const double* k, double t, double T, double out[3]) {
  double w = TWO_PI / T, half = 0.5 * k[0];
  double s, c;
  sin_cos(w * t, &s, &c);
  out[0] = k[1] - half * c;
  out[1] = half * w * s;
  out[2] = half * w * w * c;
}

static double pymod1(double x) {   /* Python's x % 1.0 */
  double r = fmod(x, 1.0);
  if (r < 0) r += 1.0;
  return r;
}

static void pitch_angle(const double* k, double t, double T, double out[3]) {
  double d = k[4];
  double eta_down = k[2], eta_up = M_PI - k[3];
  double u = pymod1(t / T - k[5] + 0.5) - 0.5;
  double s, start, change;
  if (fabs(u) < 0.5 * d) {
    s = (u + 0.5 * d) / d; start = eta_up; change = eta_down - eta_up;
  } else if (fabs(u) > 0.5 - 0.5 * d) {
    s = (u > 0 ? u - (0.5 - 0.5 * d) : u + 0.5 + 0.5 * d) / d;
    start = eta_down; change = eta_up - eta_down;
  } else {
    out[0] = u > 0 ? eta_down : eta_up; out[1] = 0; out[2] = 0;
    return;
  }
  double tau = d * T, sin_s, cos_s;
  sin_cos(TWO_PI * s, &sin_s, &cos_s);
  out[0] = start + change * (s - sin_s / TWO_PI);
  out[1] = change * (1 - cos_s) / tau;
  out[2] = change * TWO_PI * sin_s / (tau * tau);
}

static void joint_angles(const double* k, double t, double T, double q[3], double qd[3],
                         double qdd[3]) {
  double phi[3], eta[3];
  stroke_angle(k, t, T, phi);
  pitch_angle(k, t, T, eta);
  q[0] = phi[0]; q[1] = 0; q[2] = eta[0];
  qd[0] = phi[1]; qd[1] = 0; qd[2] = eta[1];
  qdd[0] = phi[2]; qdd[1] = 0; qdd[2] = eta[2];
}

/* joint_state of kinematics.py: angles, rates, accelerations of one wing from userdata */
static void joint_state(const double* ud, int side, double t, double T, double q[3],
                        double qd[3], double qdd[3]) {
  double ts = ud[UD_SWITCH];
  const double* knew = ud + UD_NEW + NPARAM * side;
  if (t >= ts + T) { joint_angles(knew, t, T, q, qd, qdd); return; }
  const double* kold = ud + UD_OLD + NPARAM * side;
  if (t < ts) { joint_angles(kold, t, T, q, qd, qdd); return; }
  double tau = (t - ts) / T, c, s;
  sin_cos(TWO_PI * tau, &s, &c);
  double b = tau - s / TWO_PI, bd = (1 - c) / T, bdd = TWO_PI * s / (T * T);
  double qo[3], qdo[3], qddo[3], qn[3], qdn[3], qddn[3];
  joint_angles(kold, t, T, qo, qdo, qddo);
  joint_angles(knew, t, T, qn, qdn, qddn);
  for (int j = 0; j < 3; j++) {
    double dq = qn[j] - qo[j], dqd = qdn[j] - qdo[j];
    q[j] = qo[j] + b * dq;
    qd[j] = qdo[j] + b * dqd + bd * dq;
    qdd[j] = qddo[j] + b * (qddn[j] - qddo[j]) + 2 * bd * dqd + bdd * dq;
  }
}

static void matvec3(const double A[9], const double v[3], double out[3]) {
  for (int i = 0; i < 3; i++) out[i] = A[3 * i] * v[0] + A[3 * i + 1] * v[1] + A[3 * i + 2] * v[2];
}

static void mattvec3(const double A[9], const double v[3], double out[3]) {
  for (int i = 0; i < 3; i++) out[i] = A[i] * v[0] + A[3 + i] * v[1] + A[6 + i] * v[2];
}

static void cross3(const double a[3], const double b[3], double out[3]) {
  double o0 = a[1] * b[2] - a[2] * b[1], o1 = a[2] * b[0] - a[0] * b[2],
         o2 = a[0] * b[1] - a[1] * b[0];
  out[0] = o0; out[1] = o1; out[2] = o2;
}

/* Wing orientation, angular velocity and acceleration relative to the body, from the joint
 * angles (by their cosines cq and sines sq), rates and accelerations (kinematics.
 * joint_motion). Each joint axis is +-e_k, so the joint's axis in body axes is +-column k
 * of the rotation so far, and composing its rotation mixes the other two columns. */
static void joint_motion(const Entry* e, int side, const double cq[3], const double sq[3],
                         const double qd[3], const double qdd[3], double R[9],
                         double omega[3], double omega_dot[3]) {
  memcpy(R, e->stroke_plane, sizeof(e->stroke_plane));
  omega[0] = omega[1] = omega[2] = 0;
  omega_dot[0] = omega_dot[1] = omega_dot[2] = 0;
  for (int i = 0; i < 3; i++) {
    int k = AXIS_INDEX[side][i], p = (k + 1) % 3, q = (k + 2) % 3;
    double sign = AXIS_SIGN[side][i], c = cq[i], s = sign * sq[i];
    double a[3] = {sign * R[k], sign * R[3 + k], sign * R[6 + k]}, wxa[3];
    cross3(omega, a, wxa);
    for (int j = 0; j < 3; j++) {
      omega_dot[j] = omega_dot[j] + qdd[i] * a[j] + qd[i] * wxa[j];
      omega[j] = omega[j] + qd[i] * a[j];
    }
    for (int row = 0; row < 3; row++) {   /* R <- R Rot_k(angle) */
      double rp = R[3 * row + p], rq = R[3 * row + q];
      R[3 * row + p] = c * rp + s * rq;
      R[3 * row + q] = c * rq - s * rp;
    }
  }
}

/* ---- aerodynamics (aero.py) ---------------------------------------------------------- */

/* The instruction set of the version of the callbacks this CPU runs (see MJH_SIMD_CLONES). */
const char* mjh_instruction_set(void) {
#if defined(MJH_RUNTIME_VERSIONS)
  __builtin_cpu_init();
  if (__builtin_cpu_supports("x86-64-v4")) return "x86-64-v4 (AVX-512, FMA)";
  if (__builtin_cpu_supports("x86-64-v3")) return "x86-64-v3 (AVX2, FMA)";
  return "x86-64 baseline";
#else
  return "the build's target (no runtime versions)";
#endif
}

/* For the tests, over arrays: tanh(x), alone and as sign_switches(x, -x / 2, 3 x) gives it;
 * atan2(|x|, |y|); sin and cos of y (sincos_moderate); 1/sqrt(|x|) (reciprocal_sqrt).
 * mjh_kernels runs the instruction set the callbacks use here, mjh_kernels_baseline the
 * baseline x86-64 (or the only) one. */
static inline __attribute__((always_inline)) void kernels(const double* x, const double* y,
                                                          int n, double* out) {
  for (int i = 0; i < n; i++) {
    double x1 = x[i], x2 = -0.5 * x[i], x3 = 3.0 * x[i];
    out[i] = tanh_branchless(x1);
    sign_switches(x1, x2, x3, expm1_minus_2abs(x1), expm1_minus_2abs(x2), expm1_minus_2abs(x3),
                  out + n + i, out + 2 * n + i);
    out[3 * n + i] = atan2_first_quadrant(fabs(x[i]), fabs(y[i]));
    sincos_moderate(y[i], out + 4 * n + i, out + 5 * n + i);
    out[6 * n + i] = reciprocal_sqrt(fabs(x[i]));
  }
}

MJH_SIMD_CLONES void mjh_kernels(const double* x, const double* y, int n, double* out) {
  kernels(x, y, n, out);
}

void mjh_kernels_baseline(const double* x, const double* y, int n, double* out) {
  kernels(x, y, n, out);
}

/* Translational + rotational force of each strip in its wing's frame (aero.strip_forces),
 * from the strip's chordwise and normal velocity v_c, v_n and its wing's pitch rate
 * alpha_dot (wing axes). With L = q C_L sign, D = q C_D and q = 1/2 rho c width |v|:
 * f_x = L v_n - D v_c, f_z = -L v_c - D v_n. The work is split in passes over the strips with
 * no loop-carried state, short dependency chains and no library calls, so that each
 * vectorises and the processor overlaps its iterations: the speeds and the
 * three tanh arguments; their exponentials; the forces. */
static inline __attribute__((always_inline)) void strip_forces(
    const Entry* e, int dickinson, int n, const double* restrict v_c_in,
    const double* restrict v_n_in, const double* restrict alpha_dot_in, double* restrict fx,
    double* restrict fz) {
  const double* q_coeff = e->q_coeff;
  const double* rot_coeff = e->rot_coeff;
  const int rotational = e->rotational;
  const double inv_eps_lift = 1.0 / e->eps_lift, inv_eps_rot = 1.0 / e->eps_rot;
  const double two_ct = 2.0 * e->ct, cd0 = e->cd0, cd90 = e->cd90;
  const double lift_scale = e->lift_scale, drag_scale = e->drag_scale;
  /* the tanh arguments: lift direction cos alpha / eps and sin alpha / eps, rotational
   * force v_c / eps_rot; m: their expm1_minus_2abs */
  double speed[2 * MAXSTRIP], inv[2 * MAXSTRIP];
  double arg_c[2 * MAXSTRIP], arg_n[2 * MAXSTRIP], arg_r[2 * MAXSTRIP];
  double m_c[2 * MAXSTRIP], m_n[2 * MAXSTRIP], m_r[2 * MAXSTRIP];
  for (int i = 0; i < n; i++) {
    double v_c = v_c_in[i], v_n = v_n_in[i], s2 = v_c * v_c + v_n * v_n;
    /* below 1e-280 (mm/ms)^2 the speed counts as 0, where every force term is 0 */
    double r = reciprocal_sqrt(s2 > 1e-280 ? s2 : 1.0);
    speed[i] = s2 > 1e-280 ? s2 * r : 0.0;
    inv[i] = r;
    arg_c[i] = v_c * r * inv_eps_lift;
    arg_n[i] = v_n * r * inv_eps_lift;
    arg_r[i] = v_c * inv_eps_rot;
  }
  for (int i = 0; i < n; i++) m_c[i] = expm1_minus_2abs(arg_c[i]);
  for (int i = 0; i < n; i++) m_n[i] = expm1_minus_2abs(arg_n[i]);
  for (int i = 0; i < n; i++) m_r[i] = expm1_minus_2abs(arg_r[i]);
  for (int i = 0; i < n; i++) {
    double v_c = v_c_in[i], v_n = v_n_in[i];
    double vc2 = v_c * v_c, vn2 = v_n * v_n, abs_vc = fabs(v_c), abs_vn = fabs(v_n);
    double k = q_coeff[i] * inv[i];               /* q / |v|^2 */
    double lift_k, drag_k;                        /* C_L |v|^2, C_D |v|^2 */
    if (dickinson) {      /* Dickinson et al. 1999: alpha in degrees in the formulas */
      const double deg = M_PI / 180.0;
      double alpha = atan2_first_quadrant(abs_vn, abs_vc), speed2 = vc2 + vn2;
      double sin_l, cos_l, sin_d, cos_d;   /* of 2.13 alpha - 7.20 deg, 2.04 alpha - 9.82 deg */
      sincos_moderate(2.13 * alpha - 7.20 * deg, &sin_l, &cos_l);
      sincos_moderate(2.04 * alpha - 9.82 * deg, &sin_d, &cos_d);
      lift_k = speed2 * (0.225 + 1.58 * sin_l);
      drag_k = speed2 * (1.92 - 1.55 * cos_d);
    } else {              /* Berman & Wang 2007: 2 C_T sin a cos a, C_D0 cos^2 + C_D90 sin^2 */
      lift_k = two_ct * abs_vc * abs_vn;
      drag_k = cd0 * vc2 + cd90 * vn2;
    }
    double lift_switch, rot_switch;   /* tanh(v_c/|v|eps) tanh(v_n/|v|eps), tanh(v_c/eps_rot) */
    sign_switches(arg_c[i], arg_n[i], arg_r[i], m_c[i], m_n[i], m_r[i], &lift_switch,
                  &rot_switch);
    double lift = k * lift_k * lift_switch * lift_scale, drag = k * drag_k * drag_scale;
    fx[i] = lift * v_n - drag * v_c;
    double f_z = -lift * v_c - drag * v_n;
    double f_rot = rot_coeff[i] * speed[i] * alpha_dot_in[i] * rot_switch;
    fz[i] = rotational ? f_z + f_rot : f_z;
  }
}

/* Quasi-steady forces and moments about the roots of both wings (aero.quasi_steady_wrench),
 * their strips in one loop: R[side] maps wing axes to world, vel[side] is the wing's
 * (angular, linear) velocity at its root in world axes, the results are in world axes. The
 * strip sums run in four interleaved partial sums, so they vectorise too. */
MJH_SIMD_CLONES static void quasi_steady_wrenches(const Entry* e, const double* R[2],
                                                  const double vel[2][6], double force[2][3],
                                                  double torque[2][3]) {
  const int stride = e->stride, total = 2 * stride;
  double v_c[2 * MAXSTRIP], v_n[2 * MAXSTRIP], alpha_dot[2 * MAXSTRIP];
  double fx[2 * MAXSTRIP], fz[2 * MAXSTRIP];
  for (int side = 0; side < 2; side++) {
    double v[3], w[3];
    mattvec3(R[side], vel[side] + 3, v);
    mattvec3(R[side], vel[side], w);
    const double* y = e->strip_y + side * stride;
    double* vc = v_c + side * stride;
    double* vn = v_n + side * stride;
    double* ad = alpha_dot + side * stride;
    for (int i = 0; i < stride; i++) {   /* past n: y = 0, no area, so no force */
      vc[i] = v[0] - w[2] * y[i];
      vn[i] = v[2] + w[0] * y[i];
      ad[i] = -w[1];
    }
  }
  if (e->coeff == 0) strip_forces(e, 1, total, v_c, v_n, alpha_dot, fx, fz);
  else strip_forces(e, 0, total, v_c, v_n, alpha_dot, fx, fz);
  for (int side = 0; side < 2; side++) {
    const double* y = e->strip_y + side * stride;
    const double* x = e->strip_x_cp + side * stride;
    const double* px = fx + side * stride;
    const double* pz = fz + side * stride;
    double s_fx[4] = {0}, s_fz[4] = {0}, s_t0[4] = {0}, s_t1[4] = {0}, s_t2[4] = {0};
    for (int i = 0; i < stride; i += 4) {
      for (int l = 0; l < 4; l++) {
        s_fx[l] += px[i + l]; s_fz[l] += pz[i + l];
        s_t0[l] += y[i + l] * pz[i + l]; s_t1[l] += -x[i + l] * pz[i + l];
        s_t2[l] += -y[i + l] * px[i + l];
      }
    }
#define SUM4(a) (((a)[0] + (a)[1]) + ((a)[2] + (a)[3]))
    double fw[3] = {SUM4(s_fx), 0, SUM4(s_fz)}, tw[3] = {SUM4(s_t0), SUM4(s_t1), SUM4(s_t2)};
#undef SUM4
    matvec3(R[side], fw, force[side]);
    matvec3(R[side], tw, torque[side]);
  }
}

/* Impulse-form added-mass force and moment about the root (aero.added_mass_wrench), from the
 * wing's orientation R, angular velocity and acceleration relative to the body (body axes;
 * the results too). In wing axes each strip gives, with V_n = w_x y - w_y x,
 * f = m_a (-V_n w_y, V_n w_x, -dV_n/dt) at (x, y, 0); V_n is linear in (x, y), so the sums
 * over the strips are those of the strip moments am_* (registration), in closed form. */
static void added_mass_wrench(const Entry* e, int side, const double R[9],
                              const double omega[3], const double omega_dot[3],
                              double force[3], double torque[3]) {
  double w[3], wd[3];
  mattvec3(R, omega, w);
  mattvec3(R, omega_dot, wd);
  double sx = e->am_x[side], sy = e->am_y[side];
  double sxx = e->am_xx[side], sxy = e->am_xy[side], syy = e->am_yy[side];
  double vn = w[0] * sy - w[1] * sx;               /* sum m_a V_n */
  double vn_x = w[0] * sxy - w[1] * sxx;           /* sum m_a V_n x */
  double vn_y = w[0] * syy - w[1] * sxy;           /* sum m_a V_n y */
  double fw[3] = {-vn * w[1], vn * w[0], -(wd[0] * sy - wd[1] * sx)};
  double tw[3] = {-(wd[0] * syy - wd[1] * sxy),    /* sum y f_z */
                  wd[0] * sxy - wd[1] * sxx,       /* -sum x f_z */
                  w[0] * vn_x + w[1] * vn_y};      /* sum x f_y - y f_x */
  matvec3(R, fw, force);
  matvec3(R, tw, torque);
}

static int symmetric(const double* ud) {
  return memcmp(ud + UD_OLD, ud + UD_OLD + NPARAM, NPARAM * sizeof(double)) == 0 &&
         memcmp(ud + UD_NEW, ud + UD_NEW + NPARAM, NPARAM * sizeof(double)) == 0;
}

/* The prescribed motion of both wings at d->time: joint angles, rates and accelerations,
 * and (when first asked for) the added-mass wrench in body axes, which depends on nothing
 * else. In symmetric flapping (left and right parameters equal) the joint states are the
 * same for both wings (the axes are mirrored), and are computed once. All of it is a
 * function of the registration, the time and the userdata only, and is asked for again and
 * again at one time: by the drive right after the aerodynamics, and at the two RK4 stages
 * that share a time (and the next step's first). So the last result is kept per thread,
 * keyed on exactly those inputs. */
typedef struct {
  int valid, sym, have_added_mass;
  const Entry* entry;
  unsigned long long generation;
  double time, userdata[UD_SWITCH + 1];
  double q[2][3], qd[2][3], qdd[2][3];
  double am_force[2][3], am_torque[2][3];   /* added mass about each wing root, body axes */
} PrescribedMotion;

static __thread PrescribedMotion last_motion;

static PrescribedMotion* prescribed_motion(const Entry* e, const mjData* d) {
  PrescribedMotion* c = &last_motion;
  const size_t ud_size = sizeof(c->userdata);
  if (c->valid && c->entry == e && c->generation == e->generation && c->time == d->time &&
      memcmp(c->userdata, d->userdata, ud_size) == 0) {
    return c;
  }
  c->valid = 0;
  c->have_added_mass = 0;
  c->sym = symmetric(d->userdata);
  joint_state(d->userdata, 0, d->time, e->period, c->q[0], c->qd[0], c->qdd[0]);
  if (c->sym) {
    memcpy(c->q[1], c->q[0], sizeof(c->q[0]));
    memcpy(c->qd[1], c->qd[0], sizeof(c->qd[0]));
    memcpy(c->qdd[1], c->qdd[0], sizeof(c->qdd[0]));
  } else {
    joint_state(d->userdata, 1, d->time, e->period, c->q[1], c->qd[1], c->qdd[1]);
  }
  c->entry = e;
  c->generation = e->generation;
  c->time = d->time;
  memcpy(c->userdata, d->userdata, ud_size);
  c->valid = 1;
  return c;
}

/* the added-mass wrench of both wings in body axes, into the cache entry */
static void prescribed_added_mass(const Entry* e, PrescribedMotion* c) {
  if (c->have_added_mass) return;
  double cq[2][3], sq[2][3];
  for (int side = 0; side < (c->sym ? 1 : 2); side++) {
    for (int j = 0; j < 3; j++) sin_cos(c->q[side][j], &sq[side][j], &cq[side][j]);
  }
  if (c->sym) { memcpy(cq[1], cq[0], sizeof(cq[0])); memcpy(sq[1], sq[0], sizeof(sq[0])); }
  for (int side = 0; side < 2; side++) {
    double Rr[9], wr[3], wdr[3];
    joint_motion(e, side, cq[side], sq[side], c->qd[side], c->qdd[side], Rr, wr, wdr);
    added_mass_wrench(e, side, Rr, wr, wdr, c->am_force[side], c->am_torque[side]);
  }
  c->have_added_mass = 1;
}

/* The inflow actuator's control (insect/inflow.py, InflowDisc.control): the value that makes
 * its filter dynamics (ctrl - v) / tau the Pitt-Peters rate (T - 2 rho A |V_c + v| v) / m_a,
 * for the inflow v, the thrust T along the disc normal and the disc's climb velocity V_c. */
static double inflow_control(const Entry* e, double inflow, double thrust, double climb) {
  double flux = 2.0 * e->rho * e->disc_area * fabs(climb + inflow) * inflow;
  return inflow + (thrust - flux) / (4.0 * e->rho * e->disc_area * e->hover_inflow);
}

/* One wing's sector of the disc (handler.sector_centroid): its area centroid from the hinge
 * in stroke-plane axes, (2/3) R sin(Phi/2) / (Phi/2) out along the wing's span direction at
 * the mean stroke angle, for the kinematics k. */
static void sector_centroid(const double* k, int side, double radius, double out[3]) {
  double half = 0.5 * k[0];
  double d = half > 0 ? 2.0 / 3.0 * radius * sin(half) / half : 2.0 / 3.0 * radius;
  out[0] = d * sin(k[1]);
  out[1] = (side == 0 ? d : -d) * cos(k[1]);
  out[2] = 0;
}

/* sector_centroid of the kinematics in force at t: blended as joint_state blends the angles */
static void disc_offset(const Entry* e, const double* ud, int side, double t, double out[3]) {
  double ts = ud[UD_SWITCH], T = e->period;
  const double* knew = ud + UD_NEW + NPARAM * side;
  const double* kold = ud + UD_OLD + NPARAM * side;
  if (t >= ts + T || t < ts) {
    sector_centroid(t < ts ? kold : knew, side, e->disc_radius, out);
    return;
  }
  double tau = (t - ts) / T, s, c, o[3], n[3];
  sin_cos(TWO_PI * tau, &s, &c);
  double b = tau - s / TWO_PI;
  sector_centroid(kold, side, e->disc_radius, o);
  sector_centroid(knew, side, e->disc_radius, n);
  for (int j = 0; j < 3; j++) out[j] = o[j] + b * (n[j] - o[j]);
}

/* The Wagner lag (docs/stateful-aero.md section 7; aero.section_circulation): the
 * quasi-steady circulation of a wing's reference section (y = +-r_2 on the pitch axis, chord
 * c_bar) for its root velocity v and angular velocity w in wing axes, 1/2 c_bar |V| C_L
 * times the lift's direction switch; *speed: |V|. */
static double section_circulation(const Entry* e, int side, const double v[3],
                                  const double w[3], double* speed) {
  double y = side == 0 ? e->lag_y : -e->lag_y;
  double v_c = v[0] - w[2] * y, v_n = v[2] + w[0] * y, s2 = v_c * v_c + v_n * v_n;
  if (!(s2 > 0)) {
    *speed = 0;
    return 0;
  }
  double sp = sqrt(s2), av = fabs(v_n), ac = fabs(v_c), c_lift;
  if (e->coeff == 0) {   /* Dickinson et al. 1999 */
    double sin_l, cos_l;
    sincos_moderate(2.13 * atan2_first_quadrant(av, ac) - 7.20 * M_PI / 180.0, &sin_l, &cos_l);
    c_lift = 0.225 + 1.58 * sin_l;
  } else {               /* Berman & Wang 2007: C_T sin 2 alpha */
    c_lift = 2.0 * e->ct * ac * av / s2;
  }
  double sign = tanh_branchless(v_c / (sp * e->eps_lift)) *
                tanh_branchless(v_n / (sp * e->eps_lift));
  *speed = sp;
  return 0.5 * e->lag_chord * sp * c_lift * e->lift_scale * sign;
}

/* One wing's lag terms: out[0] the change dGamma of its reference circulation (through the
 * air, root velocity and angular velocity vel_air = (w, v) in world axes, less that of its
 * motion relative to the body, vel_wing), out[1] the section's speed through the air, and the
 * force (out[2..4]) and moment about the wing root (out[5..7]) of a unit deficit, world axes
 * (aero.deficit_wrench: each strip gains rho dr (c / c_bar) (v_n, -v_c), summed in closed
 * form over the strip moments). */
static void lag_terms(const Entry* e, int side, const double R[9], const double vel_air[6],
                      const double vel_wing[6], double out[8]) {
  double v[3], w[3], vw[3], ww[3], speed, unused;
  mattvec3(R, vel_air + 3, v);
  mattvec3(R, vel_air, w);
  mattvec3(R, vel_wing + 3, vw);
  mattvec3(R, vel_wing, ww);
  out[0] = section_circulation(e, side, v, w, &speed) -
           section_circulation(e, side, vw, ww, &unused);
  out[1] = speed;
  double k = e->rho * e->width, s0 = e->lag_s0, s1 = e->lag_s1[side], s2 = e->lag_s2;
  double fx = k * (v[2] * s0 + w[0] * s1), fz = -k * (v[0] * s0 - w[2] * s1);
  double fw[3] = {fx, 0, fz};
  double tw[3] = {-k * (v[0] * s1 - w[2] * s2),                          /* sum y f_z */
                  k * (v[0] * e->lag_x0 - w[2] * e->lag_x1[side]),       /* -sum x f_z */
                  -k * (v[2] * s1 + w[0] * s2)};                         /* -sum y f_x */
  matvec3(R, fw, out + 2);
  matvec3(R, tw, out + 5);
}

/* The lag's circulation deficit of one wing, D = sum_i A_i (z_i - dGamma), from its states z
 * (slow, fast) and the change dGamma (circulation.CirculationLag.deficit). */
static double lag_deficit(const double z[2], double change) {
  return 0.165 * (z[0] - change) + 0.335 * (z[1] - change);
}

/* per-wing force (world) and moment about the body CoM (world), out[12]; each strip's
 * velocity through the air gains inflow n (n the disc normal, world axes): the inflow's
 * perturbation from hover, or 0. With inflow_out (not NULL, a model with an inflow state),
 * inflow_out[0] is the thrust (the quasi-steady forces along n) and inflow_out[1] the disc's
 * climb velocity along n: that of its area centroid, the mean of the two wings' sectors'
 * (fixed in the body for given kinematics). */
static void wing_wrenches(const Entry* e, const mjModel* m, const mjData* d, double out[12],
                          double inflow, double inflow_out[2], const double lag_state[4],
                          double lag_out[16]) {
  const double* body_rot = d->xmat + 9 * e->body_id;
  const double* centre = d->xpos + 3 * e->body_id;
  const PrescribedMotion* motion = NULL;
  if (e->added_mass) {
    PrescribedMotion* c = prescribed_motion(e, d);
    prescribed_added_mass(e, c);
    motion = c;
  }
  const double* R[2];
  double vel[2][6], force[2][3], torque[2][3], normal[3] = {0, 0, 0}, climb = 0;
  double body_vel[6], wing_vel[2][6];   /* wing_vel: each wing's motion relative to the body */
  if (e->inflow_act >= 0) matvec3(body_rot, e->disc_normal, normal);
  if (e->inflow_act >= 0 || e->lag) mj_objectVelocity(m, d, mjOBJ_XBODY, e->body_id, body_vel, 0);
  for (int side = 0; side < 2; side++) {
    R[side] = d->xmat + 9 * e->wing_id[side];
    mj_objectVelocity(m, d, mjOBJ_XBODY, e->wing_id[side], vel[side], 0);
    if (e->lag) {
      double arm[3], spin[3];
      for (int j = 0; j < 3; j++) arm[j] = d->xpos[3 * e->wing_id[side] + j] - centre[j];
      cross3(body_vel, arm, spin);
      for (int j = 0; j < 3; j++) {
        wing_vel[side][j] = vel[side][j] - body_vel[j];
        wing_vel[side][3 + j] = vel[side][3 + j] - body_vel[3 + j] - spin[j];
      }
    }
    if (e->inflow_act >= 0) {   /* the wing frame's origin is its hinge, fixed in the body */
      double offset[3], in_body[3], r[3], spin[3];
      disc_offset(e, d->userdata, side, d->time, offset);
      matvec3(e->stroke_plane, offset, in_body);
      matvec3(body_rot, in_body, r);
      cross3(body_vel, r, spin);
      climb += 0.5 * ((vel[side][3] + spin[0]) * normal[0] +
                      (vel[side][4] + spin[1]) * normal[1] +
                      (vel[side][5] + spin[2]) * normal[2]);
      for (int j = 0; j < 3; j++) vel[side][3 + j] += inflow * normal[j];
    }
  }
  quasi_steady_wrenches(e, R, (const double (*)[6])vel, force, torque);
  for (int side = 0; e->lag && side < 2; side++) {
    double terms[8];
    lag_terms(e, side, R[side], vel[side], wing_vel[side], terms);
    if (lag_state) {
      double deficit = lag_deficit(lag_state + 2 * side, terms[0]);
      for (int j = 0; j < 3; j++) {
        force[side][j] += deficit * terms[2 + j];
        torque[side][j] += deficit * terms[5 + j];
      }
    }
    if (lag_out) {   /* the unit deficit's moment about the body CoM */
      double arm[3], axf[3];
      for (int j = 0; j < 3; j++) arm[j] = d->xpos[3 * e->wing_id[side] + j] - centre[j];
      cross3(arm, terms + 2, axf);
      double* o = lag_out + 8 * side;
      o[0] = terms[0];
      o[1] = terms[1];
      for (int j = 0; j < 3; j++) {
        o[2 + j] = terms[2 + j];
        o[5 + j] = terms[5 + j] + axf[j];
      }
    }
  }
  if (inflow_out) {
    inflow_out[0] = 0;
    for (int j = 0; j < 3; j++) inflow_out[0] += (force[0][j] + force[1][j]) * normal[j];
    inflow_out[1] = climb;
  }
  for (int side = 0; side < 2; side++) {
    int wid = e->wing_id[side];
    if (motion) {
      double fb[3], tb[3];
      matvec3(body_rot, motion->am_force[side], fb);
      matvec3(body_rot, motion->am_torque[side], tb);
      for (int j = 0; j < 3; j++) {
        force[side][j] = force[side][j] + fb[j];
        torque[side][j] = torque[side][j] + tb[j];
      }
    }
    double arm[3], axf[3];
    for (int j = 0; j < 3; j++) arm[j] = d->xpos[3 * wid + j] - centre[j];
    cross3(arm, force[side], axf);
    for (int j = 0; j < 3; j++) {
      out[6 * side + j] = force[side][j];
      out[6 * side + 3 + j] = torque[side][j] + axf[j];
    }
  }
}

/* The inflow's perturbation from hover that acts on the wings: act - v_0, or 0 without an
 * inflow state. */
static double inflow_perturbation(const Entry* e, const mjData* d) {
  return e->inflow_act >= 0 ? d->act[e->inflow_adr] - e->hover_inflow : 0.0;
}

/* The lag's four states as d holds them (left slow, left fast, right slow, right fast). */
static void lag_states(const Entry* e, const mjData* d, double z[4]) {
  for (int s = 0; s < 2; s++) {
    for (int t = 0; t < 2; t++) z[2 * s + t] = d->act[e->lag_adr[s][t]];
  }
}

/* For the Python side: the wrenches at the current state (positions and cvel computed). */
int mjh_wrenches(const mjModel* m, const mjData* d, double out[12]) {
  const Entry* e = lookup(m);
  if (!e) return -1;
  double z[4];
  if (e->lag) lag_states(e, d, z);
  wing_wrenches(e, m, d, out, inflow_perturbation(e, d), NULL, e->lag ? z : NULL, NULL);
  return 0;
}

/* Both wings' wrenches act on the body about its origin p: summed, and applied once. On a
 * body that is a child of the world, whose own dofs are all its chain has, the generalized
 * force of dof i is what mj_applyFT computes with the body Jacobian at p, written with its
 * com-based motion axis (w_i, v_i) = cdof_i about c = subtree_com of the body:
 * v_i . F + w_i . (T + (p - c) x F). */
void mjh_passive(const mjModel* m, mjData* d) {
  const Entry* e = lookup(m);
  if (!e) {
    refuse_attached_copy(m);
    return;
  }
  if (!e->aero_on) return;
  double w[12], force[3], torque[3], inflow[2], z[4], lag[16];
  if (e->lag) lag_states(e, d, z);
  if (e->inflow_act >= 0) {
    wing_wrenches(e, m, d, w, inflow_perturbation(e, d), inflow, e->lag ? z : NULL,
                  e->lag ? lag : NULL);
    d->ctrl[e->inflow_act] = inflow_control(e, d->act[e->inflow_adr], inflow[0], inflow[1]);
  } else {
    wing_wrenches(e, m, d, w, 0.0, NULL, e->lag ? z : NULL, e->lag ? lag : NULL);
  }
  for (int s = 0; e->lag && s < 2; s++) {   /* Jones' rates on the section's clock */
    double change = lag[8 * s], ratio = lag[8 * s + 1] / e->lag_U;
    for (int t = 0; t < 2; t++) {
      double state = z[2 * s + t];
      d->ctrl[e->lag_act[s][t]] = state + ratio * (change - state);
    }
  }
  for (int j = 0; j < 3; j++) {
    force[j] = w[j] + w[6 + j];
    torque[j] = w[3 + j] + w[9 + j];
  }
  const double* p = d->xpos + 3 * e->body_id;
  if (!e->root_body) {
    mj_applyFT(m, d, force, torque, p, e->body_id, d->qfrc_passive);
    return;
  }
  const double* c = d->subtree_com + 3 * e->body_id;
  double arm[3] = {p[0] - c[0], p[1] - c[1], p[2] - c[2]}, moment[3];
  cross3(arm, force, moment);
  for (int j = 0; j < 3; j++) moment[j] += torque[j];
  for (int i = 0; i < e->nbody; i++) {
    const double* axis = d->cdof + 6 * e->body_dofs[i];
    d->qfrc_passive[e->body_dofs[i]] += axis[0] * moment[0] + axis[1] * moment[1] +
                                        axis[2] * moment[2] + axis[3] * force[0] +
                                        axis[4] * force[1] + axis[5] * force[2];
  }
}

/* ---- wing drive (the numpy drive: drive.apply_drive) --------------------------------- */

/* inverse of a symmetric positive-definite 3 x 3 matrix by cofactors (one division) */
static void inverse3(const double A[9], double inv[9]) {
  double c00 = A[4] * A[8] - A[5] * A[7], c01 = A[5] * A[6] - A[3] * A[8],
         c02 = A[3] * A[7] - A[4] * A[6];
  double r = 1.0 / (A[0] * c00 + A[1] * c01 + A[2] * c02);
  inv[0] = c00 * r;
  inv[1] = (A[2] * A[7] - A[1] * A[8]) * r;
  inv[2] = (A[1] * A[5] - A[2] * A[4]) * r;
  inv[3] = c01 * r;
  inv[4] = (A[0] * A[8] - A[2] * A[6]) * r;
  inv[5] = (A[2] * A[3] - A[0] * A[5]) * r;
  inv[6] = c02 * r;
  inv[7] = (A[1] * A[6] - A[0] * A[7]) * r;
  inv[8] = (A[0] * A[4] - A[1] * A[3]) * r;
}

/* x = A^-1 b for a symmetric positive-definite n x n A (row-major, n <= 6; A is overwritten).
 * n = 3: by the cofactor inverse; n = 6: by 3 x 3 blocks [P Q^T; Q R], with the Schur
 * complement S = R - Q P^-1 Q^T; otherwise by Cholesky. MuJoCo's mju_cholFactor/Solve do
 * this for any n; these short, shallow forms cost half as much, and the drive runs at every
 * stage of every step. */
static void spd_solve(double* A, int n, const double* b, double* x) {
  if (n == 3) {
    double inv[9];
    inverse3(A, inv);
    matvec3(inv, b, x);
    return;
  }
  if (n == 6) {
    double P[9], Q[9], R[9], Pinv[9], W[9], S[9], Sinv[9], y[3], t[3];
    for (int i = 0; i < 3; i++) {
      for (int j = 0; j < 3; j++) {
        P[3 * i + j] = A[6 * i + j];
        Q[3 * i + j] = A[6 * (i + 3) + j];
        R[3 * i + j] = A[6 * (i + 3) + j + 3];
      }
    }
    inverse3(P, Pinv);
    for (int i = 0; i < 3; i++) {           /* W = Q P^-1 */
      for (int j = 0; j < 3; j++) {
        W[3 * i + j] = Q[3 * i] * Pinv[j] + Q[3 * i + 1] * Pinv[3 + j] + Q[3 * i + 2] * Pinv[6 + j];
      }
    }
    for (int i = 0; i < 3; i++) {           /* S = R - W Q^T, y = b_2 - W b_1 */
      for (int j = 0; j < 3; j++) {
        S[3 * i + j] = R[3 * i + j] - (W[3 * i] * Q[3 * j] + W[3 * i + 1] * Q[3 * j + 1] +
                                       W[3 * i + 2] * Q[3 * j + 2]);
      }
      y[i] = b[3 + i] - (W[3 * i] * b[0] + W[3 * i + 1] * b[1] + W[3 * i + 2] * b[2]);
    }
    inverse3(S, Sinv);
    matvec3(Sinv, y, x + 3);
    for (int i = 0; i < 3; i++) {           /* x_1 = P^-1 (b_1 - Q^T x_2) */
      t[i] = b[i] - (Q[i] * x[3] + Q[3 + i] * x[4] + Q[6 + i] * x[5]);
    }
    matvec3(Pinv, t, x);
    return;
  }
  double inv_diag[6], y[6];
  for (int j = 0; j < n; j++) {
    double s = A[n * j + j];
    for (int k = 0; k < j; k++) s -= A[n * j + k] * A[n * j + k];
    double l = sqrt(s);
    A[n * j + j] = l;
    inv_diag[j] = 1.0 / l;
    for (int i = j + 1; i < n; i++) {
      double t = A[n * i + j];
      for (int k = 0; k < j; k++) t -= A[n * i + k] * A[n * j + k];
      A[n * i + j] = t * inv_diag[j];
    }
  }
  for (int i = 0; i < n; i++) {           /* L y = b */
    double t = b[i];
    for (int k = 0; k < i; k++) t -= A[n * i + k] * y[k];
    y[i] = t * inv_diag[i];
  }
  for (int i = n - 1; i >= 0; i--) {      /* L^T x = y */
    double t = y[i];
    for (int k = i + 1; k < n; k++) t -= A[n * k + i] * x[k];
    x[i] = t * inv_diag[i];
  }
}

void mjh_control(const mjModel* m, mjData* d) {
  const Entry* e = lookup(m);
  if (!e) {
    refuse_attached_copy(m);
    return;
  }
  int nv = m->nv;
  if (nv > 12) return;
  double omega = 1.0 / (e->bandwidth * m->opt.timestep);
  double kp = omega * omega, kd = 2.0 * omega;
  double a_w[6];
  const PrescribedMotion* c = prescribed_motion(e, d);
  for (int side = 0; side < 2; side++) {
    for (int j = 0; j < 3; j++) {
      double qj = d->qpos[e->wing_qpos[side][j]], vj = d->qvel[e->wing_dof[side][j]];
      a_w[3 * side + j] = c->qdd[side][j] + kp * (c->q[side][j] - qj) +
                          kd * (c->qd[side][j] - vj);
    }
  }
  double f[12];   /* every generalized force but the drive's */
  for (int i = 0; i < nv; i++) f[i] = d->qfrc_passive[i] - d->qfrc_bias[i] + d->qfrc_applied[i];
  for (int b = 0; b < m->nbody; b++) {
    const double* x = d->xfrc_applied + 6 * b;
    if (x[0] != 0 || x[1] != 0 || x[2] != 0 || x[3] != 0 || x[4] != 0 || x[5] != 0) {
      mj_applyFT(m, d, x, x + 3, d->xipos + 3 * b, b, f);
    }
  }
  /* body rows: M_bb a_b = f_b - M_bw a_w; wing rows: tau = M_wb a_b + M_ww a_w - f_w, with
   * the blocks read from the rows of the sparse lower triangle (see bb_row) */
  const double* M = d->M;
  int nb = e->nbody;
  double Mbb[36], rhs[6], a_b[6], tau[6];
  for (int i = 0; i < nb; i++) {
    const double* row = M + e->bb_row[i];
    for (int j = 0; j <= i; j++) Mbb[nb * i + j] = Mbb[nb * j + i] = row[j];
    rhs[i] = f[e->body_dofs[i]];
  }
  for (int w = 0; w < 6; w++) {
    const double* row = M + e->bw_row[w];
    for (int i = 0; i < nb; i++) rhs[i] -= row[i] * a_w[w];
  }
  spd_solve(Mbb, nb, rhs, a_b);
  for (int w = 0; w < 6; w++) {
    const double* row = M + e->bw_row[w];
    double t = -f[e->wing_dofs[w]];
    for (int i = 0; i < nb; i++) t += row[i] * a_b[i];
    tau[w] = t;
  }
  for (int n = 0; n < e->n_ww; n++) {
    int i = e->ww_i[n], j = e->ww_j[n];
    double v = M[e->ww_k[n]];
    tau[i] += v * a_w[j];
    if (i != j) tau[j] += v * a_w[i];
  }
  for (int i = 0; i < 6; i++) d->ctrl[e->wing_act[i / 3][i % 3]] = tau[i];
}

/* ---- body-fixed cycle mean (trim.cycle_mean) ------------------------------------------ */

/* One phase's terms of the cycle mean: the wings' wrenches (wing_wrenches' layout) and the
 * moment of each wing's weight about the body CoM, world axes. */
typedef struct {
  double w[12];
  double weight_moment[2][3];
  double lag[16];   /* the lag terms (wing_wrenches' lag_out), with a lag */
} PhaseTerms;

/* The terms of phase k of n: the wings placed on the analytic kinematics at t = k T / n, the
 * body as d has it. d's wing state and time are overwritten. */
static void phase_terms(const Entry* e, const mjModel* m, mjData* d, int k, int n,
                        PhaseTerms* terms) {
  double t = k * e->period / n;
  d->time = t;
  const PrescribedMotion* c = prescribed_motion(e, d);   /* wing_wrenches reuses it */
  for (int side = 0; side < 2; side++) {
    for (int j = 0; j < 3; j++) {
      d->qpos[e->wing_qpos[side][j]] = c->q[side][j];
      d->qvel[e->wing_dof[side][j]] = c->qd[side][j];
    }
  }
  mj_kinematics(m, d);
  mj_comPos(m, d);
  mj_comVel(m, d);
  /* the inflow as d holds it; no lag deficit, its terms for the caller */
  wing_wrenches(e, m, d, terms->w, inflow_perturbation(e, d), NULL, NULL,
                e->lag ? terms->lag : NULL);
  for (int side = 0; side < 2; side++) {
    int wid = e->wing_id[side];
    double arm[3], weight[3];
    for (int j = 0; j < 3; j++) {
      arm[j] = d->xipos[3 * wid + j] - d->xpos[3 * e->body_id + j];
      weight[j] = m->body_mass[wid] * m->opt.gravity[j];
    }
    cross3(arm, weight, terms->weight_moment[side]);
  }
}

typedef struct {
  const Entry* e;
  const mjModel* m;
  mjData* d;
  int first, last, n;   /* phases [first, last) of n */
  PhaseTerms* terms;    /* the whole cycle's, indexed by phase */
} PhaseRange;

static void* phase_range(void* arg) {
  PhaseRange* r = (PhaseRange*)arg;
  for (int k = r->first; k < r->last; k++) phase_terms(r->e, r->m, r->d, k, r->n, &r->terms[k]);
  return NULL;
}

#define MJH_MAXTHREAD 64

/* The body state (qpos, qvel of the body joints) and the kinematics (userdata) are taken from
 * d[0]; d[1] .. d[ndata - 1], when given, must hold the same, and each computes a share of
 * the phases in a thread of its own (d[0] in the caller's). The wings are placed on the
 * analytic kinematics at n uniform phases. out[15]: aero force (3), aero moment about the
 * body CoM (3), wing-weight moment (3), left and right wing force (6), all cycle means in
 * world axes, summed phase by phase in order whatever ndata (so bitwise the same), with no
 * Wagner-lag deficit; with lag (not NULL) and a lag, each phase's lag terms (_qsaero.h). The
 * datas' wing state and time are overwritten. */
int mjh_cycle_mean(const mjModel* m, mjData** d, int ndata, int n, double out[15],
                   double* lag) {
  const Entry* e = lookup(m);
  if (!e || n < 1 || ndata < 1) return -1;
  if (ndata > MJH_MAXTHREAD) ndata = MJH_MAXTHREAD;
  if (ndata > n) ndata = n;
  PhaseTerms* terms = (PhaseTerms*)malloc(sizeof(PhaseTerms) * (size_t)n);
  if (!terms) return -1;
  PhaseRange ranges[MJH_MAXTHREAD];
  pthread_t threads[MJH_MAXTHREAD];
  int started[MJH_MAXTHREAD] = {0};
  for (int i = 0; i < ndata; i++) {
    ranges[i] = (PhaseRange){e, m, d[i], (int)((long)n * i / ndata),
                             (int)((long)n * (i + 1) / ndata), n, terms};
  }
  for (int i = 1; i < ndata; i++) {
    started[i] = pthread_create(&threads[i], NULL, phase_range, &ranges[i]) == 0;
  }
  phase_range(&ranges[0]);
  for (int i = 1; i < ndata; i++) {
    if (started[i]) pthread_join(threads[i], NULL);
    else phase_range(&ranges[i]);   /* no thread to be had: this one does it */
  }
  for (int i = 0; i < 15; i++) out[i] = 0;
  for (int k = 0; k < n; k++) {
    const PhaseTerms* p = &terms[k];
    for (int side = 0; side < 2; side++) {
      for (int j = 0; j < 3; j++) {
        out[j] += p->w[6 * side + j];
        out[3 + j] += p->w[6 * side + 3 + j];
        out[9 + 3 * side + j] += p->w[6 * side + j];
      }
      for (int j = 0; j < 3; j++) out[6 + j] += p->weight_moment[side][j];
    }
  }
  if (lag && e->lag) {
    for (int k = 0; k < n; k++) memcpy(lag + 16 * (size_t)k, terms[k].lag, sizeof(terms[k].lag));
  }
  free(terms);
  for (int i = 0; i < 15; i++) out[i] /= n;
  return 0;
}
