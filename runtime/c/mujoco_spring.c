/* The passive-force callback of runtime.mujoco (MuJoCo's mjcb_passive, against the wheel's headers): for each
 * registered plant (keyed by its mjModel) it assembles the generated model's state x = (q, theta, dq, dtheta)
 * from qpos / qvel, calls the generated flexibility_torque (our C, 3.1 per joint) and adds -tau_e to the link
 * dof, +tau_e to the rotor dof (the link and motor equations 3.5-3.6). Other models go to the callback found
 * before the first plant (a C function), if any. Slots are published with release stores and read with acquire
 * loads: plants stepped in several threads each find their own entry; the callback keeps no other state. */
#include <stddef.h>
#include <mujoco/mujoco.h>

#define SPRING_MAX_PLANTS 64
#define SPRING_MAX_JOINTS 32

typedef int (*spring_flex)(const double *x, const double *p, double *out);

typedef struct {
    const mjModel *model; /* NULL: a free slot */
    spring_flex flex;
    const double *p;
    int n;
    int qpos[2 * SPRING_MAX_JOINTS];
    int dof[2 * SPRING_MAX_JOINTS];
    int status; /* the last non-zero status of flex, 0 if none */
} spring_plant;

static spring_plant plants[SPRING_MAX_PLANTS];
static mjfGeneric previous = NULL;

int spring_add(const mjModel *m, void *flex, const double *p, int n, const int *qpos, const int *dof) {
    if (m == NULL || flex == NULL || p == NULL || n < 1 || n > SPRING_MAX_JOINTS) return -1;
    for (int i = 0; i < SPRING_MAX_PLANTS; i++) {
        spring_plant *s = &plants[i];
        if (__atomic_load_n(&s->model, __ATOMIC_ACQUIRE) != NULL) continue;
        s->flex = (spring_flex)flex;
        s->p = p;
        s->n = n;
        for (int j = 0; j < 2 * n; j++) {
            s->qpos[j] = qpos[j];
            s->dof[j] = dof[j];
        }
        s->status = 0;
        __atomic_store_n(&s->model, m, __ATOMIC_RELEASE);
        return i;
    }
    return -2; /* every slot taken */
}

int spring_remove(const mjModel *m) {
    for (int i = 0; i < SPRING_MAX_PLANTS; i++)
        if (__atomic_load_n(&plants[i].model, __ATOMIC_ACQUIRE) == m) {
            __atomic_store_n(&plants[i].model, NULL, __ATOMIC_RELEASE);
            return 0;
        }
    return -1;
}

/* The status of the plant's last failed flexibility_torque call, and reset it; -1: not registered. */
int spring_status(const mjModel *m) {
    for (int i = 0; i < SPRING_MAX_PLANTS; i++)
        if (__atomic_load_n(&plants[i].model, __ATOMIC_ACQUIRE) == m) {
            int s = plants[i].status;
            plants[i].status = 0;
            return s;
        }
    return -1;
}

void spring_set_previous(void *prev) { previous = (mjfGeneric)prev; }

int spring_max_plants(void) { return SPRING_MAX_PLANTS; }

void spring_passive(const mjModel *m, mjData *d) {
    for (int i = 0; i < SPRING_MAX_PLANTS; i++) {
        spring_plant *s = &plants[i];
        if (__atomic_load_n(&s->model, __ATOMIC_ACQUIRE) != m) continue;
        double x[4 * SPRING_MAX_JOINTS], tau[SPRING_MAX_JOINTS];
        int n = s->n;
        for (int j = 0; j < 2 * n; j++) {
            x[j] = d->qpos[s->qpos[j]];
            x[2 * n + j] = d->qvel[s->dof[j]];
        }
        int status = s->flex(x, s->p, tau);
        if (status != 0) {
            s->status = status;
            return;
        }
        for (int j = 0; j < n; j++) {
            d->qfrc_passive[s->dof[j]] -= tau[j];
            d->qfrc_passive[s->dof[n + j]] += tau[j];
        }
        return;
    }
    if (previous != NULL) previous(m, d);
}
