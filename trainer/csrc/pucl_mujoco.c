/* A tiny C shim between pucl-trainer and MuJoCo 2.2.x.
 *
 * Rust never sees MuJoCo's structs: every field access happens here, compiled against the installed
 * headers, so the Rust side cannot get a struct offset wrong. MuJoCo's fatal errors (mju_error, which
 * by default exits the process) are turned into return codes: the error callback longjmps back into
 * the shim function that called MuJoCo, which reports the message to Rust.
 */
#include <mujoco/mujoco.h>
#include <setjmp.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <math.h>

#if !defined(mjVERSION_HEADER) || mjVERSION_HEADER < 220 || mjVERSION_HEADER >= 300
#error "pucl's MuJoCo shim is written for the MuJoCo 2.2 C API (Debian's libmujoco-dev 2.2.2)"
#endif

/* Status codes shared with src/env/mujoco/ffi.rs. */
#define PUCL_OK 0
#define PUCL_ENGINE_ERROR 1
#define PUCL_UNSTABLE 2

static _Thread_local jmp_buf *pucl_jump = NULL;
static _Thread_local char pucl_message[512];

static void pucl_error_handler(const char *msg) {
  snprintf(pucl_message, sizeof pucl_message, "%s", msg ? msg : "(no message)");
  if (pucl_jump) {
    longjmp(*pucl_jump, 1);
  }
  /* No shim frame to return to (cannot happen: every MuJoCo call below sets one). Returning is
   * still better than MuJoCo's default exit(). */
}

/* Warnings are counted in mjData.warning[] (read below); do not print or write MUJOCO_LOG.TXT. */
static void pucl_warning_handler(const char *msg) { (void)msg; }

int pucl_mj_header_version(void) { return mjVERSION_HEADER; }

int pucl_mj_library_version(void) { return mj_version(); }

/* Installs the non-exiting error handler and the silent warning handler (idempotent). */
void pucl_mj_install_handlers(void) {
  mju_user_error = pucl_error_handler;
  mju_user_warning = pucl_warning_handler;
}

/* The message of the last engine error on this thread. */
const char *pucl_mj_last_error(void) { return pucl_message; }

/* Compiles a model from XML text (through a one-file virtual file system). NULL on failure, with
 * the compiler's message in err. */
mjModel *pucl_mj_load_xml(const char *xml, char *err, int err_size) {
  static const char *name = "pucl_model.xml";
  mjModel *volatile m = NULL;
  mjVFS *volatile vfs = (mjVFS *)malloc(sizeof(mjVFS));
  if (!vfs) {
    snprintf(err, err_size, "out of memory for the virtual file system");
    return NULL;
  }
  jmp_buf here;
  jmp_buf *saved = pucl_jump;
  pucl_jump = &here;
  if (setjmp(here) == 0) {
    int size = (int)strlen(xml);
    mj_defaultVFS(vfs);
    if (mj_makeEmptyFileVFS(vfs, name, size) != 0) {
      snprintf(err, err_size, "cannot create the virtual model file");
    } else {
      int i = mj_findFileVFS(vfs, name);
      memcpy(vfs->filedata[i], xml, (size_t)size);
      err[0] = 0;
      m = mj_loadXML(name, vfs, err, err_size);
      if (!m && err[0] == 0) {
        snprintf(err, err_size, "mj_loadXML failed without a message");
      }
    }
  } else {
    snprintf(err, err_size, "%s", pucl_message);
    m = NULL;
  }
  pucl_jump = saved;
  mj_deleteVFS(vfs);
  free(vfs);
  return m;
}

void pucl_mj_delete_model(mjModel *m) { mj_deleteModel(m); }

int pucl_mj_nq(const mjModel *m) { return m->nq; }
int pucl_mj_nv(const mjModel *m) { return m->nv; }
int pucl_mj_nu(const mjModel *m) { return m->nu; }
int pucl_mj_na(const mjModel *m) { return m->na; }
int pucl_mj_nbody(const mjModel *m) { return m->nbody; }
double pucl_mj_timestep(const mjModel *m) { return m->opt.timestep; }

/* The model's reference configuration qpos0 (nq values). */
void pucl_mj_qpos0(const mjModel *m, double *out) { memcpy(out, m->qpos0, sizeof(double) * m->nq); }

/* Control range of each actuator (nu pairs low, high); 0 if the actuator's control is unlimited. */
int pucl_mj_ctrlrange(const mjModel *m, double *out) {
  for (int i = 0; i < m->nu; i++) {
    if (!m->actuator_ctrllimited[i]) return 0;
    out[2 * i] = m->actuator_ctrlrange[2 * i];
    out[2 * i + 1] = m->actuator_ctrlrange[2 * i + 1];
  }
  return 1;
}

mjData *pucl_mj_make_data(const mjModel *m) {
  mjData *volatile d = NULL;
  jmp_buf here;
  jmp_buf *saved = pucl_jump;
  pucl_jump = &here;
  if (setjmp(here) == 0) {
    d = mj_makeData(m);
  } else {
    d = NULL;
  }
  pucl_jump = saved;
  return d;
}

void pucl_mj_delete_data(mjData *d) { mj_deleteData(d); }

static int all_finite(const double *v, int n) {
  for (int i = 0; i < n; i++) {
    if (!isfinite(v[i])) return 0;
  }
  return 1;
}

/* What mj_resetData does, without clearing the whole mjData buffer (about 1 MB for the Ant's njmax,
 * 20-40 % of a 5-step environment step): the header (stack pointer, diagnostics, sizes, time) and
 * every array that mj_step reads before writing (qpos = qpos0, qvel, act, ctrl, applied forces,
 * qacc, the solver's warm start qacc_warmstart, act_dot, userdata, sensordata, mocap poses). Every
 * other buffer entry is recomputed from these by mj_forward, so a step after this reset is
 * bit-identical to one after mj_resetData (trainer/tests/ant.rs checks it against full_reset). */
static void pucl_reset(const mjModel *m, mjData *d) {
  d->pstack = 0;
  d->maxuse_stack = 0;
  d->maxuse_con = 0;
  d->maxuse_efc = 0;
  memset(d->warning, 0, sizeof d->warning);
  memset(d->timer, 0, sizeof d->timer);
  memset(d->solver, 0, sizeof d->solver);
  d->solver_iter = 0;
  d->solver_nnz = 0;
  mju_zero(d->solver_fwdinv, 2);
  d->ne = 0;
  d->nf = 0;
  d->nefc = 0;
  d->ncon = 0;
  d->time = 0;
  mju_zero(d->energy, 2);
  mju_copy(d->qpos, m->qpos0, m->nq);
  mju_zero(d->qvel, m->nv);
  mju_zero(d->act, m->na);
  mju_zero(d->ctrl, m->nu);
  mju_zero(d->qfrc_applied, m->nv);
  mju_zero(d->xfrc_applied, 6 * m->nbody);
  mju_zero(d->qacc, m->nv);
  mju_zero(d->qacc_warmstart, m->nv);
  mju_zero(d->act_dot, m->na);
  mju_zero(d->userdata, m->nuserdata);
  mju_zero(d->sensordata, m->nsensordata);
  for (int i = 0; i < m->nbody; i++) {
    int id = m->body_mocapid[i];
    if (id >= 0) {
      mju_copy3(d->mocap_pos + 3 * id, m->body_pos + 3 * i);
      mju_copy4(d->mocap_quat + 4 * id, m->body_quat + 4 * i);
    }
  }
}

/* Stateless simulation: resets d, sets (qpos, qvel, ctrl), runs nstep mj_step and writes the state
 * reached. Returns PUCL_OK, PUCL_ENGINE_ERROR (message via pucl_mj_last_error) or PUCL_UNSTABLE
 * (message via pucl_mj_last_error: MuJoCo flagged a bad qpos/qvel/qacc/ctrl, i.e. it reset the simulation, or the result is not finite);
 * *warning receives the mjtWarning index in the unstable case (-1 for a non-finite result).
 *
 * If cfrc_ext_out is not NULL it receives mjData.cfrc_ext (nbody x 6: the external, i.e. contact,
 * force and torque on each body) of the last timestep. MuJoCo 2.x fills cfrc_ext only in
 * mj_rnePostConstraint, which mj_step does not call unless a force sensor needs it, so it is called
 * here, after the last mj_step: it uses the constraint forces and accelerations that step computed.
 *
 * full_reset: reset with mj_resetData instead of pucl_reset (the reference the tests compare with). */
int pucl_mj_step_state(const mjModel *m, mjData *d, const double *qpos, const double *qvel,
                       const double *ctrl, int nstep, double *qpos_out, double *qvel_out,
                       double *cfrc_ext_out, int full_reset, int *warning) {
  volatile int status = PUCL_OK;
  jmp_buf here;
  jmp_buf *saved = pucl_jump;
  pucl_jump = &here;
  *warning = -1;
  if (setjmp(here) == 0) {
    if (full_reset) {
      mj_resetData(m, d);
    } else {
      pucl_reset(m, d);
    }
    memcpy(d->qpos, qpos, sizeof(double) * m->nq);
    memcpy(d->qvel, qvel, sizeof(double) * m->nv);
    memcpy(d->ctrl, ctrl, sizeof(double) * m->nu);
    for (int k = 0; k < nstep && status == PUCL_OK; k++) {
      mj_step(m, d);
      const int bad[4] = {mjWARN_BADQPOS, mjWARN_BADQVEL, mjWARN_BADQACC, mjWARN_BADCTRL};
      for (int j = 0; j < 4; j++) {
        if (d->warning[bad[j]].number > 0) {
          static const char *what[4] = {"bad number in qpos", "bad number in qvel",
                                        "bad number in qacc (MuJoCo reset the simulation)",
                                        "bad number in ctrl"};
          snprintf(pucl_message, sizeof pucl_message, "%s (step %d of %d)", what[j], k + 1, nstep);
          *warning = bad[j];
          status = PUCL_UNSTABLE;
          break;
        }
      }
    }
    if (status == PUCL_OK) {
      if (!all_finite(d->qpos, m->nq) || !all_finite(d->qvel, m->nv)) {
        snprintf(pucl_message, sizeof pucl_message, "the state reached is not finite");
        status = PUCL_UNSTABLE;
      } else {
        memcpy(qpos_out, d->qpos, sizeof(double) * m->nq);
        memcpy(qvel_out, d->qvel, sizeof(double) * m->nv);
        if (cfrc_ext_out) {
          mj_rnePostConstraint(m, d);
          memcpy(cfrc_ext_out, d->cfrc_ext, sizeof(double) * 6 * m->nbody);
        }
      }
    }
  } else {
    status = PUCL_ENGINE_ERROR;
  }
  pucl_jump = saved;
  return status;
}

/* Raises a MuJoCo error through mju_error inside a guarded frame (for tests of the error path).
 * Returns PUCL_ENGINE_ERROR when the handler caught it. */
int pucl_mj_raise_error(const char *msg) {
  volatile int status = PUCL_OK;
  jmp_buf here;
  jmp_buf *saved = pucl_jump;
  pucl_jump = &here;
  if (setjmp(here) == 0) {
    mju_error(msg);
  } else {
    status = PUCL_ENGINE_ERROR;
  }
  pucl_jump = saved;
  return status;
}
