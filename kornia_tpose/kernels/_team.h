/*
 * Work shared out over the caller's OpenMP team (used by the native kernels of
 * kornia_tpose.kernels).
 *
 * The caller passes the address of its OpenMP runtime's GOMP_parallel (the entry point
 * GCC's "#pragma omp parallel" calls; LLVM's and Intel's runtimes export it too), found
 * in the process at run time (kornia_tpose.kernels.parallel.openmp_team_entry): the work
 * then runs on the threads torch's own operations use (no threads of the kernels' own,
 * no second runtime), each thread taking the next item until none is left. Without one
 * (0), or with one thread, the items run in order on the calling thread.
 */
#ifndef KORNIA_TPOSE_TEAM_H
#define KORNIA_TPOSE_TEAM_H

#include <Python.h>
#include <stdint.h>

typedef void (*team_fn)(void (*)(void *), void *, unsigned, unsigned);

typedef struct {
    void (*work)(void *data, Py_ssize_t item);
    void *data;
    Py_ssize_t items;
    Py_ssize_t next; /* the next item to take, shared by the team */
} TeamJob;

static void
team_member(void *shared)
{
    TeamJob *job = (TeamJob *)shared;
    for (;;) {
        Py_ssize_t item = __atomic_fetch_add(&job->next, 1, __ATOMIC_RELAXED);
        if (item >= job->items)
            return;
        job->work(job->data, item);
    }
}

/* Run work(data, i) for every i < items, on a team of min(threads, items) threads. */
static void
run_on_team(void (*work)(void *, Py_ssize_t), void *data, Py_ssize_t items,
            unsigned long long team, int threads)
{
    TeamJob job = {work, data, items, 0};
    if (team != 0 && threads > 1 && items > 1) {
        unsigned size = (unsigned)(threads < items ? threads : items);
        ((team_fn)(uintptr_t)team)(team_member, &job, size, 0);
    } else {
        for (Py_ssize_t i = 0; i < items; ++i)
            work(data, i);
    }
}

#endif
