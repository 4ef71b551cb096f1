// riceomm plugin: what the kernels share - thread slices, per-thread force buffers, registration.
#ifndef RICEOMM_THREADS_H_
#define RICEOMM_THREADS_H_

#include "openmm/KernelFactory.h"
#include "openmm/Platform.h"
#include "openmm/Vec3.h"
#include "openmm/internal/ThreadPool.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <functional>
#include <map>
#include <mutex>
#include <string>
#include <thread>
#include <utility>
#include <vector>

namespace riceomm {

// Items [lo, hi) of thread t of nt over n items: fixed, contiguous slices.
inline std::pair<int, int> threadRange(int n, int t, int nt) {
    return {(int) ((long long) n * t / nt), (int) ((long long) n * (t + 1) / nt)};
}

// A pool of n - 1 threads that, after a task, spin for a while (PAUSES busy waits, then yielding to
// other processes up to SPIN_US) before they sleep, the
// caller being thread 0. The phases of a step follow each other within microseconds, so its threads
// stay awake across a step and are not woken by the kernel each time (OpenMM's ThreadPool sleeps
// on a condition variable after every task: tens of microseconds per wake-up on an idle virtual
// machine, several phases per step). The pool only runs tasks: how work is sliced is the caller's
// (the force kernels' SLICES below). One pool per thread count, for the
// process's life; a second caller while it is busy falls back to OpenMM's pool.
class SpinPool {
public:
    static constexpr double SPIN_US = 200.0;
    static constexpr int PAUSES = 2000;  // busy-wait iterations before spinning turns to yielding

    explicit SpinPool(int n) : n_(n) {
        for (int t = 1; t < n; t++)
            std::thread([this, t] { loop(t); }).detach();
    }

    // fn(t) for t in [0, n); returns when all are done
    void run(const std::function<void(int)>& fn) {
        task_ = &fn;
        remaining_.store(n_ - 1, std::memory_order_relaxed);
        {
            std::lock_guard<std::mutex> g(m_);
            epoch_.fetch_add(1, std::memory_order_release);
        }
        cv_.notify_all();
        fn(0);
        for (int spins = 0; remaining_.load(std::memory_order_acquire) != 0; spins++)
            spins < PAUSES ? relax() : std::this_thread::yield();
    }

    std::mutex busy;

private:
    static inline void relax() {
#if defined(__x86_64__) || defined(__i386__)
        __builtin_ia32_pause();
#else
        std::this_thread::yield();
#endif
    }

    void loop(int t) {
        uint64_t seen = 0;  // the epoch at construction: a task published before this thread ran is not missed
        for (;;) {
            auto start = std::chrono::steady_clock::now();
            int spins = 0;
            uint64_t e;
            while ((e = epoch_.load(std::memory_order_acquire)) == seen) {
                if (++spins % 256 == 0 && std::chrono::duration<double, std::micro>(
                                              std::chrono::steady_clock::now() - start).count() > SPIN_US) {
                    std::unique_lock<std::mutex> lk(m_);
                    cv_.wait(lk, [&] { return epoch_.load(std::memory_order_acquire) != seen; });
                } else {
                    spins < PAUSES ? relax() : std::this_thread::yield();  // yield: a loaded machine's
                }                                                          // other processes get the core
            }
            seen = e;
            (*task_)(t);
            remaining_.fetch_sub(1, std::memory_order_acq_rel);
        }
    }

    const int n_;
    const std::function<void(int)>* task_ = nullptr;
    std::atomic<uint64_t> epoch_{0};
    std::atomic<int> remaining_{0};
    std::mutex m_;
    std::condition_variable cv_;
};

inline SpinPool& spinPool(int n) {
    static std::mutex guard;
    static std::map<int, SpinPool*> pools;  // never freed: detached threads live as long as the process
    std::lock_guard<std::mutex> g(guard);
    SpinPool*& p = pools[n];
    if (p == nullptr)
        p = new SpinPool(n);
    return *p;
}

// Threads riceomm's kernels use, set from Python (riceomm_set_threads; 0: the platform pool's count).
// The Reference platform's pool has one thread per core and no property to change it; a sweep's
// one-run-per-core workers set 1. One value per process: the last one set.
inline std::atomic<int>& threadOverride() {
    static std::atomic<int> n{0};
    return n;
}

inline int threadCount(OpenMM::ThreadPool& pool) {
    const int n = threadOverride().load(std::memory_order_relaxed);
    return n > 0 ? n : pool.getNumThreads();
}

// fn(pool, t) for every thread t in [0, nt) (the caller's threadCount(pool), read once, as its
// slices are sized by it), returning when all are done: on the calling thread with one thread, else
// on a SpinPool of nt threads (one after another on the calling thread if that pool is busy).
template <class Fn>
inline void parallelFor(OpenMM::ThreadPool& pool, int nt, Fn fn) {
    if (nt <= 1) {
        fn(pool, 0);
        return;
    }
    SpinPool& sp = spinPool(nt);
    std::unique_lock<std::mutex> lock(sp.busy, std::try_to_lock);
    if (!lock.owns_lock()) {
        for (int t = 0; t < nt; t++)
            fn(pool, t);
        return;
    }
    const std::function<void(int)> task = [&](int t) { fn(pool, t); };
    sp.run(task);
}

// The fixed number of work slices of a force kernel, whatever the thread count: slice s has its own
// force buffer and energy, the slices are spread over the threads, and their buffers and energies
// are added in slice order, so a run's forces and energy are the same bit for bit on 1, 2 or 16
// threads (a thread count above SLICES leaves the extra threads idle in these kernels).
constexpr int SLICES = 8;

// Beads [lo, hi) that slice s writes; a slice's buffer is zeroed and read over that range only.
using SliceRanges = std::vector<std::pair<int, int>>;

// body(out, s) for every slice s of SLICES, returning that slice's energy: slice 0 adds into f
// itself (includeForces; one thread runs it, and no other writes f meanwhile), every other slice into its own force buffer of
// f's size, zeroed over ranges[s] (the beads it may write); the buffers are then added into f and
// the energies summed, both in slice order, so the result depends neither on the thread count nor
// on thread timing. buffers and energies are the caller's, kept between calls.
template <class Body>
double runBuffered(OpenMM::ThreadPool& pool, std::vector<std::vector<OpenMM::Vec3>>& buffers,
                   std::vector<double>& energies, const SliceRanges& ranges, std::vector<OpenMM::Vec3>& f,
                   bool includeForces, Body body) {
    const int nt = threadCount(pool), n = (int) f.size();
    buffers.resize(SLICES);
    energies.assign(SLICES, 0.0);
    parallelFor(pool, nt, [&](OpenMM::ThreadPool&, int t) {
        const auto [s0, s1] = threadRange(SLICES, t, nt);
        for (int s = s0; s < s1; s++) {
            if (s == 0 && includeForces) {
                energies[s] = body(f, s);
                continue;
            }
            if ((int) buffers[s].size() != n)
                buffers[s].assign(n, OpenMM::Vec3());
            else
                std::fill(buffers[s].begin() + ranges[s].first, buffers[s].begin() + ranges[s].second, OpenMM::Vec3());
            energies[s] = body(buffers[s], s);
        }
    });
    if (includeForces) {
        parallelFor(pool, nt, [&](OpenMM::ThreadPool&, int t) {
            const auto [lo, hi] = threadRange(n, t, nt);
            for (int s = 1; s < SLICES; s++) {
                const int a = std::max(lo, ranges[s].first), b = std::min(hi, ranges[s].second);
                const std::vector<OpenMM::Vec3>& buf = buffers[s];
                for (int i = a; i < b; i++)
                    f[i] += buf[i];
            }
        });
    }
    double e = 0.0;
    for (int s = 0; s < SLICES; s++)
        e += energies[s];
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
