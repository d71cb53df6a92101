// The few mjModel / mjData fields that fragflow-dmc reads and writes, behind functions, so that the
// Rust side depends on MuJoCo's C functions only and never on its struct layouts (which change
// between releases). Compiled against the headers of the installed MuJoCo by build.rs.
#include <mujoco/mujoco.h>

// Array fields: the numbers are mirrored by `Field` in src/mujoco.rs.
enum {
  FF_QPOS, FF_QVEL, FF_ACT, FF_CTRL, FF_QACC_WARMSTART, FF_SENSORDATA,
  FF_XPOS, FF_XMAT, FF_XIPOS, FF_GEOM_XPOS, FF_SITE_XPOS,
  FF_GEOM_POS, FF_GEOM_SIZE, FF_SITE_SIZE, FF_DOF_DAMPING, FF_JNT_RANGE,
};

// Integer fields of the model, mirrored by `IntField`.
enum { FF_JNT_TYPE, FF_JNT_LIMITED, FF_JNT_QPOSADR, FF_JNT_DOFADR, FF_SENSOR_ADR, FF_SENSOR_DIM };

// Counts, mirrored by `Count`.
enum { FF_NQ, FF_NV, FF_NU, FF_NA, FF_NBODY, FF_NJNT, FF_NGEOM, FF_NSITE, FF_NSENSOR, FF_NSENSORDATA };

// The object types that names are looked up in, mirrored by `Object`.
enum { FF_OBJ_BODY, FF_OBJ_JOINT, FF_OBJ_GEOM, FF_OBJ_SITE, FF_OBJ_SENSOR };

int ff_count(const mjModel* m, int which) {
  switch (which) {
    case FF_NQ: return m->nq;
    case FF_NV: return m->nv;
    case FF_NU: return m->nu;
    case FF_NA: return m->na;
    case FF_NBODY: return m->nbody;
    case FF_NJNT: return m->njnt;
    case FF_NGEOM: return m->ngeom;
    case FF_NSITE: return m->nsite;
    case FF_NSENSOR: return m->nsensor;
    case FF_NSENSORDATA: return m->nsensordata;
    default: return -1;
  }
}

// The array and its shape (rows x cols), or NULL for an unknown field.
mjtNum* ff_array(const mjModel* m, mjData* d, int which, int* rows, int* cols) {
  switch (which) {
    case FF_QPOS: *rows = m->nq; *cols = 1; return d->qpos;
    case FF_QVEL: *rows = m->nv; *cols = 1; return d->qvel;
    case FF_ACT: *rows = m->na; *cols = 1; return d->act;
    case FF_CTRL: *rows = m->nu; *cols = 1; return d->ctrl;
    case FF_QACC_WARMSTART: *rows = m->nv; *cols = 1; return d->qacc_warmstart;
    case FF_SENSORDATA: *rows = m->nsensordata; *cols = 1; return d->sensordata;
    case FF_XPOS: *rows = m->nbody; *cols = 3; return d->xpos;
    case FF_XMAT: *rows = m->nbody; *cols = 9; return d->xmat;
    case FF_XIPOS: *rows = m->nbody; *cols = 3; return d->xipos;
    case FF_GEOM_XPOS: *rows = m->ngeom; *cols = 3; return d->geom_xpos;
    case FF_SITE_XPOS: *rows = m->nsite; *cols = 3; return d->site_xpos;
    case FF_GEOM_POS: *rows = m->ngeom; *cols = 3; return m->geom_pos;
    case FF_GEOM_SIZE: *rows = m->ngeom; *cols = 3; return m->geom_size;
    case FF_SITE_SIZE: *rows = m->nsite; *cols = 3; return m->site_size;
    case FF_DOF_DAMPING: *rows = m->nv; *cols = 1; return m->dof_damping;
    case FF_JNT_RANGE: *rows = m->njnt; *cols = 2; return m->jnt_range;
    default: *rows = 0; *cols = 0; return 0;
  }
}

// One element of an integer model field, or -1 for an unknown field.
int ff_int(const mjModel* m, int which, int index) {
  switch (which) {
    case FF_JNT_TYPE: return m->jnt_type[index];
    case FF_JNT_LIMITED: return m->jnt_limited[index] ? 1 : 0;
    case FF_JNT_QPOSADR: return m->jnt_qposadr[index];
    case FF_JNT_DOFADR: return m->jnt_dofadr[index];
    case FF_SENSOR_ADR: return m->sensor_adr[index];
    case FF_SENSOR_DIM: return m->sensor_dim[index];
    default: return -1;
  }
}

int ff_object_type(int which) {
  switch (which) {
    case FF_OBJ_BODY: return mjOBJ_BODY;
    case FF_OBJ_JOINT: return mjOBJ_JOINT;
    case FF_OBJ_GEOM: return mjOBJ_GEOM;
    case FF_OBJ_SITE: return mjOBJ_SITE;
    case FF_OBJ_SENSOR: return mjOBJ_SENSOR;
    default: return -1;
  }
}

// The joint types, in the order of `JointType`.
int ff_joint_kind(int jnt_type) {
  switch (jnt_type) {
    case mjJNT_FREE: return 0;
    case mjJNT_BALL: return 1;
    case mjJNT_SLIDE: return 2;
    case mjJNT_HINGE: return 3;
    default: return -1;
  }
}

mjtNum ff_timestep(const mjModel* m) { return m->opt.timestep; }
mjtNum ff_time(const mjData* d) { return d->time; }
void ff_set_time(mjData* d, mjtNum time) { d->time = time; }
int ff_ncon(const mjData* d) { return d->ncon; }
int ff_header_version(void) { return mjVERSION_HEADER; }

// MuJoCo's log goes to the Rust side (tracing) instead of the console and a MUJOCO_LOG.TXT in the
// working directory.
extern void fragflow_dmc_log(int level, const char* subject);
static void ff_log_handler(const mjLogMessage* message) {
  fragflow_dmc_log(message->level == mjLOG_ERROR ? 2 : message->level == mjLOG_WARNING ? 1 : 0,
                   message->subject);
}
void ff_install_log_handler(void) { mju_setLogHandler(ff_log_handler); }
