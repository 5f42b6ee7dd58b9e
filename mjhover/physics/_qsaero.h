/* The interface of mjhover's compiled aerodynamics (mjhover/physics/_qsaero.c) to Python.
 *
 * mjhover/physics/native.py loads the library with ctypes and mirrors what is declared here: the
 * registration struct field for field (native.Registration, a ctypes.Structure) and the
 * constants. At load it compares mjh_interface_version(), mjh_nparam() and
 * mjh_registration_size() with its own INTERFACE_VERSION, kinematics.N_PARAMS and
 * ctypes.sizeof(Registration), and refuses a library that disagrees (mjhover then runs on
 * numpy). Any change to the struct or to a function's signature raises
 * MJH_INTERFACE_VERSION, here and in native.py.
 */
#ifndef MJHOVER_QSAERO_H
#define MJHOVER_QSAERO_H

#include <mujoco/mujoco.h>

#define MJH_INTERFACE_VERSION 7   /* 1: mjh_register took two positional arrays (ints, reals);
                                   * 2: no registration ids, no model signature, no table queries;
                                   * 3: no lift_scale, drag_scale;
                                   * 4: mjh_cycle_mean took one mjData;
                                   * 5: no inflow state;
                                   * 6: no Wagner lag states */
#define MJH_NPARAM 6              /* kinematic parameters per wing (kinematics.N_PARAMS) */
#define MJH_MAXSTRIP 200          /* strips per wing (the spec's limit) */
#define MJH_MAXBODYDOF 6          /* body dofs (a free joint's) */
#define MJH_NWINGDOF 6            /* wing dofs: two wings of 3 joints */
#define MJH_MAXENTRY 256          /* models registered at once */
#define MJH_REFUSED (-1)          /* mjh_register: the registration does not fit the model */
#define MJH_TABLE_FULL (-2)       /* mjh_register: MJH_MAXENTRY models are registered */
#define MJH_MARKER "mjhover"      /* the custom numeric field of mjhover's models (model.py):
                                   * (marker version, attachment stamp) */

/* One insect model, as native.register(handler) fills it from a WingHandler. Index fields
 * are MuJoCo ids and addresses in the registered model; side 0 is the left wing, 1 the
 * right; per wing the joints are (stroke, deviation, pitch). Lengths, mm; mass, mg; time,
 * ms. The counts say how much of each array is used, and are checked by mjh_register (so a
 * count above an array's size is refused, not read past it). */
typedef struct {
  int body_id;                       /* the body that carries the wings */
  int wing_id[2];                    /* the wing bodies */
  int wing_qpos[2][3];               /* qpos address of each wing joint */
  int wing_dof[2][3];                /* dof address of each wing joint */
  int wing_act[2][3];                /* the actuator driving each wing joint */
  int nbody_dofs;                    /* 1 to MJH_MAXBODYDOF */
  int body_dofs[MJH_MAXBODYDOF];     /* the dofs that are not the wings' */
  int nwing_dofs;                    /* MJH_NWINGDOF */
  int wing_dofs[MJH_NWINGDOF];       /* left wing's dofs, then the right's */
  int nstrip;                        /* strips per wing, 1 to MJH_MAXSTRIP */
  int coefficients;                  /* 0: Dickinson et al. 1999, 1: a Berman & Wang set */
  int rotational_force;              /* boolean: the rotational force term */
  int added_mass;                    /* boolean: the body-fixed added mass */
  int aerodynamics;                  /* boolean: mjh_passive applies the air loads */
  int inflow_act;                    /* the inflow state's actuator (a filter), -1: none */
  int lag_act[2][2];                 /* per wing, the Wagner lag's slow and fast term's
                                      * actuators (filters), all -1: none */
  double strip_width;                /* dr of every strip */
  double air_density;                /* rho, mg/mm^3 */
  double c_t, c_d0, c_d90;           /* the Berman & Wang set (0 for Dickinson) */
  double c_rot;                      /* rotational force coefficient, pi (3/4 - x0), scaled */
  double lift_scale, drag_scale;     /* factors on C_L and C_D (1: the measured set) */
  double eps_lift;                   /* tanh width of the lift direction switch */
  double eps_rot_velocity;           /* tanh width of the rotational force's switch, mm/ms */
  double period;                     /* wingbeat period */
  double stroke_plane_angle;         /* beta, rad, about the body y axis */
  double drive_bandwidth_steps;      /* drive error time constant, in timesteps */
  double disc_area;                  /* the stroke-plane disc's area A, mm^2 */
  double disc_radius;                /* its radius R (the wing length), mm */
  double hover_inflow;               /* v_0, mm/ms: the inflow whose change acts */
  double disc_normal[3];             /* the disc's normal n, body axes (unit, up) */
  double lag_reference_radius;       /* the lag's reference section: r_2, mm */
  double lag_mean_chord;             /* its chord c_bar, mm */
  double lag_reference_velocity;     /* U, mm/ms: tau_i = c_bar / (2 b_i U) */
  double span_y[2][MJH_MAXSTRIP];    /* per wing, wing-frame y of each strip centre */
  double chord[MJH_MAXSTRIP];        /* strip chord (both wings) */
  double x_cp[MJH_MAXSTRIP];         /* wing-frame x of the centre of pressure */
  double x_half_chord[MJH_MAXSTRIP]; /* wing-frame x of the half chord */
} mjhRegistration;

/* checked by native._load before anything else is called */
int mjh_interface_version(void);     /* MJH_INTERFACE_VERSION */
int mjh_nparam(void);                /* MJH_NPARAM */
int mjh_registration_size(void);     /* sizeof(mjhRegistration) */

/* Enter (or replace) m in the table, with m's signature (its sizes and its attachment stamp,
 * read now); the slot, MJH_REFUSED or MJH_TABLE_FULL. *id (if not NULL): the registration's
 * id, distinct for every registration (never 0). */
int mjh_register(const mjModel* m, const mjhRegistration* registration, unsigned long long* id);
/* Remove m's entry if it is registration `id` (0: whichever entry m has). */
void mjh_unregister(const mjModel* m, unsigned long long id);
int mjh_table_capacity(void);        /* MJH_MAXENTRY */
int mjh_table_used(void);            /* slots in use */
/* whether m is registered: its pointer is in the table and its signature is the entry's */
int mjh_registered(const mjModel* m);

/* mjcb_passive and mjcb_control: nothing for a model that is not registered, except that a
 * model carrying a nonzero attachment stamp (a copy of an attached model, or one detached by
 * env.close()) is refused with mju_error (mujoco.FatalError in Python). With an inflow state,
 * mjh_passive also sets its actuator's control, so that its filter follows Pitt-Peters'
 * momentum inflow, and with a Wagner lag its four actuators' controls, so that they follow
 * Jones' rates (docs/stateful-aero.md) */
void mjh_passive(const mjModel* m, mjData* d);
void mjh_control(const mjModel* m, mjData* d);

/* per-wing force and moment about the body CoM, world axes (with the inflow state's
 * perturbation and the Wagner lag's deficit, where the model has them); -1 if m is not
 * registered */
int mjh_wrenches(const mjModel* m, const mjData* d, double out[12]);
/* body-fixed cycle means over n phases (the inflow state, if any, as d[0] holds it), shared
 * among the ndata datas d (each in a thread of its own, the first in the caller's; all with
 * the same body state and userdata), summed in phase order; -1 if m is not registered, n < 1
 * or ndata < 1. The wrenches hold no Wagner-lag deficit; with lag (not NULL, a model with a
 * lag) lag[16 k ..] receives phase k's lag terms, per wing (left, then right): the change of
 * its reference circulation, the section's speed, and the force (3) and moment about the CoM
 * (3) of a unit deficit, world axes (the caller adds the periodic deficit) */
int mjh_cycle_mean(const mjModel* m, mjData** d, int ndata, int n, double out[15],
                   double* lag);

const char* mjh_instruction_set(void);

/* for the tests: the kernels of _qsaero_kernels.h over arrays */
void mjh_kernels(const double* x, const double* y, int n, double* out);
void mjh_kernels_baseline(const double* x, const double* y, int n, double* out);

#endif  /* MJHOVER_QSAERO_H */
