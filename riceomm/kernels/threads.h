// riceomm plugin: what the kernels share - thread slices, per-thread force buffers, registration.
#ifndef RICEOMM_THREADS_H_
#define RICEOMM_THREADS_H_

#include "openmm/KernelFactory.h"
#include "openmm/Platform.h"
#include "openmm/Vec3.h"
#include "openmm/internal/ThreadPool.h"

#include <string>
#include <utility>
#include <vector>

namespace riceomm {

// Items [lo, hi) of thread t of nt over n items: fixed, contiguous slices.
inline std::pair<int, int> threadRange(int n, int t, int nt) {
    return {(int) ((long long) n * t / nt), (int) ((long long) n * (t + 1) / nt)};
}

// fn(pool, t) for every thread t of the pool, returning when all are done. With one thread it runs
// on the calling thread: waking a sleeping pool thread and waiting for it costs tens of microseconds
// per phase on an idle virtual machine, several phases per step (the fixed cost of a small step).
template <class Fn>
inline void parallelFor(OpenMM::ThreadPool& pool, Fn fn) {
    if (pool.getNumThreads() == 1) {
        fn(pool, 0);
        return;
    }
    pool.execute(fn);
    pool.waitForThreads();
}

// body(out, t) on every thread of the pool, each with its own zeroed force buffer of f's size,
// returning that thread's energy; the buffers are then added into f (includeForces) in thread order
// and the energies summed in thread order, so the result does not depend on thread timing.
// buffers and energies are the caller's, kept between calls (no allocation per step).
template <class Body>
double runBuffered(OpenMM::ThreadPool& pool, std::vector<std::vector<OpenMM::Vec3>>& buffers,
                   std::vector<double>& energies, std::vector<OpenMM::Vec3>& f, bool includeForces, Body body) {
    const int nt = pool.getNumThreads(), n = (int) f.size();
    buffers.resize(nt);
    energies.assign(nt, 0.0);
    parallelFor(pool, [&](OpenMM::ThreadPool&, int t) {
        buffers[t].assign(n, OpenMM::Vec3());
        energies[t] = body(buffers[t], t);
    });
    if (includeForces) {
        parallelFor(pool, [&](OpenMM::ThreadPool&, int t) {
            const auto [lo, hi] = threadRange(n, t, nt);
            for (int q = 0; q < nt; q++)
                for (int i = lo; i < hi; i++)
                    f[i] += buffers[q][i];
        });
    }
    double e = 0.0;
    for (int t = 0; t < nt; t++)
        e += energies[t];
    return e;
}

// Register a new Factory for kernel `name` on the Reference and CPU platforms; returns how many.
template <class Factory>
int registerOnReferenceAndCpu(const std::string& name) {
    int registered = 0;
    for (int p = 0; p < OpenMM::Platform::getNumPlatforms(); p++) {
        OpenMM::Platform& platform = OpenMM::Platform::getPlatform(p);
        if (platform.getName() == "Reference" || platform.getName() == "CPU") {
            platform.registerKernelFactory(name, new Factory());
            registered++;
        }
    }
    return registered;
}

}  // namespace riceomm

#endif
