/* Compiled quasi-steady aerodynamics and wing drive for mjhover.
 *
 * The same maths as mjhover/aero.py, mjhover/kinematics.py and the WingHandler of
 * mjhover/sim.py (the numpy version is the readable reference; tests hold the two to 1e-12),
 * installed directly as mjcb_passive / mjcb_control. Units mm, mg, ms.
 *
 * Models are registered in a fixed table keyed by their mjModel pointer; the callbacks
 * dispatch on it and do nothing for a model that is not registered. All working memory is on
 * the stack, the only shared state is the read-only table, so the callbacks are re-entrant and
 * thread-safe (multi-threaded mujoco.rollout, mujoco.batch). Registration takes a lock.
 *
 * Kinematic parameters are read from d->userdata (layout of kinematics.py): the old and the
 * new parameters, per wing (left, right) stroke amplitude, mean stroke, alpha_down, alpha_up
 * (rad), rotation fraction, rotation timing; then the switch time. The joint angles blend from
 * old to new over one period after the switch.
 */
#include <math.h>
#include <pthread.h>
#include <string.h>

#include <mujoco/mujoco.h>

#define MAXSTRIP 200
#define MAXENTRY 256
#define NPARAM 6
#define UD_OLD 0
#define UD_NEW (2 * NPARAM)
#define UD_SWITCH (4 * NPARAM)
#define TWO_PI 6.283185307179586

typedef struct {
  const mjModel* m;
  int body_id, wing_id[2];
  int wing_qpos[2][3], wing_dof[2][3], wing_act[2][3];
  int nbody, body_dofs[6], nwing, wing_dofs[6];
  int nstrip, coeff, rotational, added_mass, aero_on;
  double span_y[2][MAXSTRIP], chord[MAXSTRIP], x_cp[MAXSTRIP], x_half[MAXSTRIP];
  double width, rho, ct, cd0, cd90, c_rot, eps_lift, eps_rot, period, beta, bandwidth;
} Entry;

static Entry table[MAXENTRY];
static volatile int used[MAXENTRY];
static volatile int nslots = 0;   /* one past the highest slot ever used */
static pthread_mutex_t lock = PTHREAD_MUTEX_INITIALIZER;

/* joint axes (stroke, deviation, pitch) per wing, as in kinematics.JOINT_AXES */
static const double AXES[2][3][3] = {
  {{0, 0, -1}, {1, 0, 0}, {0, -1, 0}},
  {{0, 0, 1}, {-1, 0, 0}, {0, -1, 0}},
};

static const Entry* lookup(const mjModel* m) {
  int n = nslots;
  for (int i = 0; i < n; i++) {
    if (used[i] && table[i].m == m) return &table[i];
  }
  return NULL;
}

/* ints: body_id, wing_id[2], wing_qpos[2][3], wing_dof[2][3], wing_act[2][3], nbody,
 *       body_dofs[nbody], nwing, wing_dofs[nwing], nstrip, coeff, rotational, added_mass,
 *       aero_on
 * reals: width, rho, ct, cd0, cd90, c_rot, eps_lift, eps_rot, period, beta, bandwidth,
 *        span_y_left[n], span_y_right[n], chord[n], x_cp[n], x_half[n]
 * Returns the slot, or -1 when the table is full or the sizes are out of range. */
int mjh_register(const mjModel* m, const int* ints, const double* reals) {
  Entry e;
  memset(&e, 0, sizeof(e));
  e.m = m;
  int k = 0;
  e.body_id = ints[k++];
  for (int s = 0; s < 2; s++) e.wing_id[s] = ints[k++];
  for (int s = 0; s < 2; s++) for (int j = 0; j < 3; j++) e.wing_qpos[s][j] = ints[k++];
  for (int s = 0; s < 2; s++) for (int j = 0; j < 3; j++) e.wing_dof[s][j] = ints[k++];
  for (int s = 0; s < 2; s++) for (int j = 0; j < 3; j++) e.wing_act[s][j] = ints[k++];
  if (m->nv > 12) return -1;   /* the drive's dense scratch matrices hold nv <= 12 */
  e.nbody = ints[k++];
  if (e.nbody < 1 || e.nbody > 6) return -1;
  for (int i = 0; i < e.nbody; i++) e.body_dofs[i] = ints[k++];
  e.nwing = ints[k++];
  if (e.nwing != 6) return -1;
  for (int i = 0; i < e.nwing; i++) e.wing_dofs[i] = ints[k++];
  e.nstrip = ints[k++];
  if (e.nstrip < 1 || e.nstrip > MAXSTRIP) return -1;
  e.coeff = ints[k++];
  e.rotational = ints[k++];
  e.added_mass = ints[k++];
  e.aero_on = ints[k++];
  int r = 0;
  e.width = reals[r++]; e.rho = reals[r++]; e.ct = reals[r++]; e.cd0 = reals[r++];
  e.cd90 = reals[r++]; e.c_rot = reals[r++]; e.eps_lift = reals[r++]; e.eps_rot = reals[r++];
  e.period = reals[r++]; e.beta = reals[r++]; e.bandwidth = reals[r++];
  int n = e.nstrip;
  for (int i = 0; i < n; i++) e.span_y[0][i] = reals[r++];
  for (int i = 0; i < n; i++) e.span_y[1][i] = reals[r++];
  for (int i = 0; i < n; i++) e.chord[i] = reals[r++];
  for (int i = 0; i < n; i++) e.x_cp[i] = reals[r++];
  for (int i = 0; i < n; i++) e.x_half[i] = reals[r++];

  pthread_mutex_lock(&lock);
  int slot = -1;
  for (int i = 0; i < MAXENTRY; i++) {        /* re-registering a model replaces it */
    if (used[i] && table[i].m == m) { slot = i; break; }
  }
  for (int i = 0; slot < 0 && i < MAXENTRY; i++) {
    if (!used[i]) slot = i;
  }
  if (slot >= 0) {
    used[slot] = 0;
    table[slot] = e;
    __sync_synchronize();
    used[slot] = 1;
    if (slot >= nslots) nslots = slot + 1;
  }
  pthread_mutex_unlock(&lock);
  return slot;
}

void mjh_unregister(const mjModel* m) {
  pthread_mutex_lock(&lock);
  for (int i = 0; i < MAXENTRY; i++) {
    if (used[i] && table[i].m == m) used[i] = 0;
  }
  pthread_mutex_unlock(&lock);
}

/* ---- kinematics (kinematics.py) ------------------------------------------------------ */

static void stroke_angle(const double* k, double t, double T, double out[3]) {
  double w = TWO_PI / T, half = 0.5 * k[0];
  double c = cos(w * t), s = sin(w * t);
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
  double tau = d * T;
  out[0] = start + change * (s - sin(TWO_PI * s) / TWO_PI);
  out[1] = change * (1 - cos(TWO_PI * s)) / tau;
  out[2] = change * TWO_PI * sin(TWO_PI * s) / (tau * tau);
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
  double tau = (t - ts) / T, c = cos(TWO_PI * tau), s = sin(TWO_PI * tau);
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

static void axis_rotation(const double a[3], double angle, double R[9]) {
  double x = a[0], y = a[1], z = a[2], c = cos(angle), s = sin(angle), C = 1 - c;
  R[0] = c + x * x * C;     R[1] = x * y * C - z * s; R[2] = x * z * C + y * s;
  R[3] = y * x * C + z * s; R[4] = c + y * y * C;     R[5] = y * z * C - x * s;
  R[6] = z * x * C - y * s; R[7] = z * y * C + x * s; R[8] = c + z * z * C;
}

static void matmul3(const double A[9], const double B[9], double C[9]) {
  for (int i = 0; i < 3; i++)
    for (int j = 0; j < 3; j++)
      C[3 * i + j] = A[3 * i] * B[j] + A[3 * i + 1] * B[3 + j] + A[3 * i + 2] * B[6 + j];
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

/* wing orientation, angular velocity and acceleration relative to the body, from the
 * joint angles, rates and accelerations (kinematics.joint_motion) */
static void joint_motion(const double q[3], const double qd[3], const double qdd[3], int side,
                         double beta, double R[9], double omega[3], double omega_dot[3]) {
  static const double yaxis[3] = {0, 1, 0};
  axis_rotation(yaxis, beta, R);
  omega[0] = omega[1] = omega[2] = 0;
  omega_dot[0] = omega_dot[1] = omega_dot[2] = 0;
  for (int i = 0; i < 3; i++) {
    double a[3], wxa[3], Ri[9], Rn[9];
    matvec3(R, AXES[side][i], a);
    cross3(omega, a, wxa);
    for (int j = 0; j < 3; j++) {
      omega_dot[j] = omega_dot[j] + qdd[i] * a[j] + qd[i] * wxa[j];
      omega[j] = omega[j] + qd[i] * a[j];
    }
    axis_rotation(AXES[side][i], q[i], Ri);
    matmul3(R, Ri, Rn);
    memcpy(R, Rn, sizeof(Rn));
  }
}

/* ---- aerodynamics (aero.py) ---------------------------------------------------------- */

/* tanh, skipping the call where the double result is exactly +-1 anyway (|x| > 19.0615) */
static double tanh1(double x) {
  return fabs(x) > 19.1 ? copysign(1.0, x) : tanh(x);
}

/* C_L, C_D at alpha = atan2(|v_n|, |v_c|); cos and sin of alpha come in directly as
 * |v_c| / |v| and |v_n| / |v| (the Berman & Wang forms need no angle at all). */
static void force_coefficients(const Entry* e, double abs_vc, double abs_vn, double speed,
                               double* cl, double* cd) {
  if (e->coeff == 0) {    /* Dickinson et al. 1999, alpha in degrees */
    double a = atan2(abs_vn, abs_vc) * 180.0 / M_PI;
    *cl = 0.225 + 1.58 * sin((2.13 * a - 7.20) * M_PI / 180.0);
    *cd = 1.92 - 1.55 * cos((2.04 * a - 9.82) * M_PI / 180.0);
  } else {                /* Berman & Wang 2007 */
    double c = speed > 0 ? abs_vc / speed : 1.0, s = speed > 0 ? abs_vn / speed : 0.0;
    *cl = e->ct * 2 * s * c;
    *cd = e->cd0 * c * c + e->cd90 * s * s;
  }
}

static void quasi_steady_wrench(const Entry* e, int side, const double R[9],
                                const double v_origin[3], const double omega[3],
                                double force[3], double torque[3]) {
  double v[3], w[3];
  mattvec3(R, v_origin, v);
  mattvec3(R, omega, w);
  double fx_sum = 0, fz_sum = 0, t0 = 0, t1 = 0, t2 = 0;
  for (int i = 0; i < e->nstrip; i++) {
    double y = e->span_y[side][i], c = e->chord[i];
    double v_c = v[0] - w[2] * y, v_n = v[2] + w[0] * y;
    double speed = sqrt(v_c * v_c + v_n * v_n);
    double safe = speed > 0 ? speed : 1.0;
    double cl, cd;
    force_coefficients(e, fabs(v_c), fabs(v_n), speed, &cl, &cd);
    double sign = tanh1(v_c / (safe * e->eps_lift)) * tanh1(v_n / (safe * e->eps_lift));
    double q_area = 0.5 * e->rho * c * e->width * speed;
    double fx = q_area * (cl * sign * v_n - cd * v_c);
    double fz = q_area * (-cl * sign * v_c - cd * v_n);
    if (e->rotational) {
      double alpha_dot = -w[1];
      fz = fz + e->c_rot * e->rho * speed * alpha_dot * c * c * e->width *
                tanh1(v_c / e->eps_rot);
    }
    fx_sum += fx; fz_sum += fz;
    t0 += y * fz; t1 += -e->x_cp[i] * fz; t2 += -y * fx;
  }
  double fw[3] = {fx_sum, 0, fz_sum}, tw[3] = {t0, t1, t2};
  matvec3(R, fw, force);
  matvec3(R, tw, torque);
}

static void added_mass_wrench(const Entry* e, int side, const double R[9],
                              const double omega[3], const double omega_dot[3],
                              double force[3], double torque[3]) {
  double w[3], wd[3];
  mattvec3(R, omega, w);
  mattvec3(R, omega_dot, wd);
  double fx_s = 0, fy_s = 0, fz_s = 0, t0 = 0, t1 = 0, t2 = 0;
  for (int i = 0; i < e->nstrip; i++) {
    double x = e->x_half[i], y = e->span_y[side][i], c = e->chord[i];
    double m_a = 0.25 * M_PI * e->rho * c * c * e->width;
    double v_n = w[0] * y - w[1] * x;
    double v_n_dot = wd[0] * y - wd[1] * x;
    double fx = -m_a * v_n * w[1], fy = m_a * v_n * w[0], fz = -m_a * v_n_dot;
    fx_s += fx; fy_s += fy; fz_s += fz;
    t0 += y * fz; t1 += -x * fz; t2 += x * fy - y * fx;
  }
  double fw[3] = {fx_s, fy_s, fz_s}, tw[3] = {t0, t1, t2};
  matvec3(R, fw, force);
  matvec3(R, tw, torque);
}

/* per-wing force (world) and moment about the body CoM (world), out[12] */
static int symmetric(const double* ud) {
  return memcmp(ud + UD_OLD, ud + UD_OLD + NPARAM, NPARAM * sizeof(double)) == 0 &&
         memcmp(ud + UD_NEW, ud + UD_NEW + NPARAM, NPARAM * sizeof(double)) == 0;
}

static void wing_wrenches(const Entry* e, const mjModel* m, const mjData* d, double out[12]) {
  const double* body_rot = d->xmat + 9 * e->body_id;
  const double* centre = d->xpos + 3 * e->body_id;
  /* joint angles are the same for both wings in symmetric flapping (mirrored axes) */
  double qs[2][3], qds[2][3], qdds[2][3];
  int sym = symmetric(d->userdata);
  for (int side = 0; side < 2; side++) {
    if (side == 1 && sym) {
      memcpy(qs[1], qs[0], sizeof(qs[0]));
      memcpy(qds[1], qds[0], sizeof(qds[0]));
      memcpy(qdds[1], qdds[0], sizeof(qdds[0]));
    } else {
      joint_state(d->userdata, side, d->time, e->period, qs[side], qds[side], qdds[side]);
    }
  }
  for (int side = 0; side < 2; side++) {
    int wid = e->wing_id[side];
    const double* R = d->xmat + 9 * wid;
    double vel[6], force[3], torque[3];
    mj_objectVelocity(m, d, mjOBJ_XBODY, wid, vel, 0);
    quasi_steady_wrench(e, side, R, vel + 3, vel, force, torque);
    if (e->added_mass) {
      double Rr[9], wr[3], wdr[3], fam[3], tam[3], fb[3], tb[3];
      joint_motion(qs[side], qds[side], qdds[side], side, e->beta, Rr, wr, wdr);
      added_mass_wrench(e, side, Rr, wr, wdr, fam, tam);
      matvec3(body_rot, fam, fb);
      matvec3(body_rot, tam, tb);
      for (int j = 0; j < 3; j++) { force[j] = force[j] + fb[j]; torque[j] = torque[j] + tb[j]; }
    }
    double arm[3], axf[3];
    for (int j = 0; j < 3; j++) arm[j] = d->xpos[3 * wid + j] - centre[j];
    cross3(arm, force, axf);
    for (int j = 0; j < 3; j++) {
      out[6 * side + j] = force[j];
      out[6 * side + 3 + j] = torque[j] + axf[j];
    }
  }
}

/* For the Python side: the wrenches at the current state (positions and cvel computed). */
int mjh_wrenches(const mjModel* m, const mjData* d, double out[12]) {
  const Entry* e = lookup(m);
  if (!e) return -1;
  wing_wrenches(e, m, d, out);
  return 0;
}

void mjh_passive(const mjModel* m, mjData* d) {
  const Entry* e = lookup(m);
  if (!e || !e->aero_on) return;
  double w[12];
  wing_wrenches(e, m, d, w);
  for (int side = 0; side < 2; side++) {
    mj_applyFT(m, d, w + 6 * side, w + 6 * side + 3, d->xpos + 3 * e->body_id, e->body_id,
               d->qfrc_passive);
  }
}

/* ---- wing drive (sim.WingHandler.control) -------------------------------------------- */

void mjh_control(const mjModel* m, mjData* d) {
  const Entry* e = lookup(m);
  if (!e) return;
  int nv = m->nv;
  if (nv > 12) return;
  double omega = 1.0 / (e->bandwidth * m->opt.timestep);
  double kp = omega * omega, kd = 2.0 * omega;
  double a_w[6];
  for (int side = 0; side < 2; side++) {
    double q[3], qd[3], qdd[3];
    joint_state(d->userdata, side, d->time, e->period, q, qd, qdd);
    for (int j = 0; j < 3; j++) {
      double qj = d->qpos[e->wing_qpos[side][j]], vj = d->qvel[e->wing_dof[side][j]];
      a_w[3 * side + j] = qdd[j] + kp * (q[j] - qj) + kd * (qd[j] - vj);
    }
  }
  double M[144], f[12];
  mj_fullM(m, d, M);
  for (int i = 0; i < nv; i++) f[i] = d->qfrc_passive[i] - d->qfrc_bias[i] + d->qfrc_applied[i];
  for (int b = 0; b < m->nbody; b++) {
    const double* x = d->xfrc_applied + 6 * b;
    if (x[0] != 0 || x[1] != 0 || x[2] != 0 || x[3] != 0 || x[4] != 0 || x[5] != 0) {
      mj_applyFT(m, d, x, x + 3, d->xipos + 3 * b, b, f);
    }
  }
  int nb = e->nbody;
  double Mbb[36], rhs[6], a_b[6];
  for (int i = 0; i < nb; i++) {
    double s = f[e->body_dofs[i]];
    for (int j = 0; j < 6; j++) s -= M[nv * e->body_dofs[i] + e->wing_dofs[j]] * a_w[j];
    rhs[i] = s;
    for (int j = 0; j < nb; j++) Mbb[nb * i + j] = M[nv * e->body_dofs[i] + e->body_dofs[j]];
  }
  mju_cholFactor(Mbb, nb, 0.0);
  mju_cholSolve(a_b, Mbb, rhs, nb);
  for (int i = 0; i < 6; i++) {
    int wi = e->wing_dofs[i];
    double tau = -f[wi];
    for (int j = 0; j < nb; j++) tau += M[nv * wi + e->body_dofs[j]] * a_b[j];
    for (int j = 0; j < 6; j++) tau += M[nv * wi + e->wing_dofs[j]] * a_w[j];
    d->ctrl[e->wing_act[i / 3][i % 3]] = tau;
  }
}

/* ---- body-fixed cycle mean (trim.cycle_mean) ------------------------------------------ */

/* The body state (qpos, qvel of the body joints) is taken from d as set by the caller; the
 * wings are placed on the analytic kinematics at n uniform phases. out[15]: aero force (3),
 * aero moment about the body CoM (3), wing-weight moment (3), left and right wing force (6),
 * all cycle means in world axes. d's wing state and time are overwritten. */
int mjh_cycle_mean(const mjModel* m, mjData* d, int n, double out[15]) {
  const Entry* e = lookup(m);
  if (!e || n < 1) return -1;
  for (int i = 0; i < 15; i++) out[i] = 0;
  for (int k = 0; k < n; k++) {
    double t = k * e->period / n;
    d->time = t;
    for (int side = 0; side < 2; side++) {
      double q[3], qd[3], qdd[3];
      joint_state(d->userdata, side, t, e->period, q, qd, qdd);
      for (int j = 0; j < 3; j++) {
        d->qpos[e->wing_qpos[side][j]] = q[j];
        d->qvel[e->wing_dof[side][j]] = qd[j];
      }
    }
    mj_kinematics(m, d);
    mj_comPos(m, d);
    mj_comVel(m, d);
    double w[12];
    wing_wrenches(e, m, d, w);
    for (int side = 0; side < 2; side++) {
      int wid = e->wing_id[side];
      double arm[3], weight[3], mom[3];
      for (int j = 0; j < 3; j++) {
        out[j] += w[6 * side + j];
        out[3 + j] += w[6 * side + 3 + j];
        out[9 + 3 * side + j] += w[6 * side + j];
        arm[j] = d->xipos[3 * wid + j] - d->xpos[3 * e->body_id + j];
        weight[j] = m->body_mass[wid] * m->opt.gravity[j];
      }
      cross3(arm, weight, mom);
      for (int j = 0; j < 3; j++) out[6 + j] += mom[j];
    }
  }
  for (int i = 0; i < 15; i++) out[i] /= n;
  return 0;
}
