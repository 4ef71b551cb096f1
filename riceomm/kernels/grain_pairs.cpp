// riceomm GrainPairForce: the cut-and-shifted Lennard-Jones adhesion between beads, with a
// Verlet list that holds only the pairs that interact.
//
// Exactly the energy and forces of riceomm's LJAdhesion CustomNonbondedForce,
//   E = s 4 eps [(sigma/r)^12 - (sigma/r)^6 - (sigma/rc)^12 + (sigma/rc)^6]  for r < rc,
// (s, eps: the Context parameters named by strengthName / epsilonName), between every pair that is
// not excluded, periodic (orthorhombic box, minimum image), in double precision.
//
// Why a kernel of our own: three quarters of a bead's neighbours within the cut-off are beads of its
// own grain that the model excludes (about 65 000 of 83 500 pairs at 27 grains). OpenMM's
// NonbondedForce evaluates them in its SIMD blocks and masks them out; this list never holds them.
// The list (cut-off + skin) is rebuilt when the beads' non-affine displacement since the last build,
// measured in box-scaled coordinates, or the shrinking of the box could bring an unlisted pair
// inside the cut-off: with lambda = min_k L_k / L0_k and d1, d2 the two largest displacements, rebuild
// when d1 + d2 > lambda (rc + skin) - rc. So a uniformly compressed box does not force rebuilds.
//
// A box edge below twice (cut-off + skin) at a build (a compressed cell, down to one cut-off) makes
// the list hold image shifts: an entry is (j, S) with r_ij = x_j - x_i + S L in the raw positions,
// every image within the cut-off (a bead may meet two images of another, or the images of its own
// grain: an exclusion removes only the image its grain's bonds span, S = 0 in raw positions, as
// when the cell is stacked into copies). Above that the list is the minimum-image one.
//
// Two more kinds of the same force carry the inter-grain cohesion of riceomm's bead-state effects
// (riceomm.effects: LoadHistoryAdhesion, CapillaryBridge), exactly their CustomNonbondedForce's energy
// and forces between beads of different grains (any image), with a per-bead state that Python sets
// live (riceomm_pair_force_set_state; the kernel reads it from the force at every evaluation):
//   history: E = -s k 1/2 (h_i + h_j) w(r), w = 1 for r <= r0, (1 - x^2)^2, x = (r - r0)/(rc - r0) below rc;
//   bridge:  E = -s k wet_i wet_j [lb (G(S_c) - G(S)) + (r0 - r)_+], S = (r - r0)_+ / lb, rc = r0 + lb S_c,
//            G(S) = 2/q atan((2 b S + a)/q), a = 1.05, b = 2.5, q = sqrt(4 b - a^2) (Willett's law).
// A third, stateless, is SoftSurfaceLayer's shell repulsion between beads of different grains:
//   soft:    E = s k (1 - r/rc)^2 (k [epsilon]; no state, no r0).
//
// One kernel serves the Reference and CPU platforms (ReferencePlatform::PlatformData); rows are
// split in SLICES fixed slices spread over the platform's threads, a force buffer per slice, summed
// in slice order (bit for bit the same on any thread count). Built and loaded by
// riceomm/kernels/plugin.py, created through XmlSerializer.

#include "openmm/CustomExternalForce.h"
#include "openmm/Force.h"
#include "openmm/Kernel.h"
#include "openmm/KernelFactory.h"
#include "openmm/KernelImpl.h"
#include "openmm/OpenMMException.h"
#include "openmm/Platform.h"
#include "openmm/internal/ContextImpl.h"
#include "openmm/internal/ForceImpl.h"
#include "openmm/internal/ThreadPool.h"
#include "openmm/reference/ReferencePlatform.h"
#include "openmm/serialization/SerializationNode.h"
#include "openmm/serialization/SerializationProxy.h"
#include "threads.h"

#include <immintrin.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <functional>
#include <map>
#include <sstream>
#include <string>
#include <type_traits>
#include <typeinfo>
#include <utility>
#include <vector>

using namespace OpenMM;

namespace riceomm {

static const char* PAIR_KERNEL_NAME = "CalcRiceommGrainPairForce";
static long long totalBuilds = 0;  // Verlet-list builds in this process (riceomm_pair_list_builds)
static long long lastListSize = 0;  // pairs in the latest list built (riceomm_pair_list_size)

// The force's pair term (its serialised "kind").
enum PairKind { KIND_LJ = 0, KIND_HISTORY = 1, KIND_BRIDGE = 2, KIND_SOFT = 3 };
static const double WILLETT_A = 1.05, WILLETT_B = 2.5;

class GrainPairForce : public Force {
public:
    int numParticles = 0, kind = KIND_LJ;
    // history / bridge / soft: each bead's grain (pairs within one grain never interact); history / bridge: its state (h or wet),
    // the pair term's k [epsilon/sigma] (soft: [epsilon]), contact distance r0 [sigma] and the bridge's length lb [sigma]
    std::vector<int> grain;
    std::vector<double> state;
    double k = 0.0, r0 = 0.0, lb = 1.0;
    std::vector<std::pair<int, int>> exclusions;
    double epsilon = 1.0, sigma = 1.0, cutoff = 2.5, strength = 1.0, skin = 0.1;
    std::string strengthName = "adhesion_strength", epsilonName = "adhesion_epsilon";
    bool usesPeriodicBoundaryConditions() const override { return true; }
protected:
    ForceImpl* createImpl() const override;
};

class CalcGrainPairKernel : public KernelImpl {
public:
    CalcGrainPairKernel(std::string name, const Platform& platform) : KernelImpl(name, platform) {}

    void initialize(const GrainPairForce& force) {
        n = force.numParticles;
        owner = &force;
        kind = force.kind;
        interOnly = kind != KIND_LJ;
        if (kind < KIND_LJ || kind > KIND_SOFT)
            throw OpenMMException("GrainPairForce: unknown kind " + std::to_string(kind));
        if (interOnly && (int) force.grain.size() != n)
            throw OpenMMException("GrainPairForce: a history, bridge or soft force needs a grain per particle");
        if (hasState(kind) && (int) force.state.size() != n)
            throw OpenMMException("GrainPairForce: a history or bridge force needs a state per particle");
        if (hasState(kind) && !(force.r0 > 0.0 && force.r0 < force.cutoff && force.lb > 0.0))
            throw OpenMMException("GrainPairForce: need 0 < r0 < cutoff and lb > 0");
        grainKey.resize(n);
        for (int i = 0; i < n; i++)
            grainKey[i] = interOnly ? force.grain[i] : i;
        k = force.k;
        r0 = force.r0;
        lb = force.lb;
        gc = bridgeG((force.cutoff - r0) / lb);
        e0 = lb * (gc - bridgeG(0.0));
        sigma = force.sigma;
        cutoff = force.cutoff;
        skin = force.skin;
        strengthName = force.strengthName;
        epsilonName = force.epsilonName;
        const double sr6 = std::pow(sigma / cutoff, 6.0);
        shift = sr6 * sr6 - sr6;
        std::vector<std::vector<int>> ex(n);
        for (const auto& p : force.exclusions) {
            if (p.first < 0 || p.second < 0 || p.first >= n || p.second >= n || p.first == p.second)
                throw OpenMMException("GrainPairForce: bad exclusion (" + std::to_string(p.first) + ", " +
                                      std::to_string(p.second) + ")");
            ex[p.first].push_back(p.second);
            ex[p.second].push_back(p.first);
        }
        exStart.assign(n + 1, 0);
        for (int i = 0; i < n; i++) {
            std::sort(ex[i].begin(), ex[i].end());
            ex[i].erase(std::unique(ex[i].begin(), ex[i].end()), ex[i].end());
            exStart[i + 1] = exStart[i] + (int) ex[i].size();
        }
        exList.clear();
        exList.reserve(exStart[n]);
        for (int i = 0; i < n; i++)
            exList.insert(exList.end(), ex[i].begin(), ex[i].end());
        built = false;
        numBuilds = 0;
    }

    double execute(ContextImpl& context, bool includeForces, bool includeEnergy) {
        auto* data = reinterpret_cast<ReferencePlatform::PlatformData*>(context.getPlatformData());
        const std::vector<Vec3>& x = *data->positions;
        std::vector<Vec3>& f = *data->forces;
        if ((int) x.size() != n)
            throw OpenMMException("GrainPairForce: the System has " + std::to_string(x.size()) +
                                  " particles, the force " + std::to_string(n));
        Vec3 a, b, c;
        context.getPeriodicBoxVectors(a, b, c);
        if (a[1] != 0.0 || a[2] != 0.0 || b[0] != 0.0 || b[2] != 0.0 || c[0] != 0.0 || c[1] != 0.0)
            throw OpenMMException("GrainPairForce: only orthorhombic boxes are supported");
        const double L[3] = {a[0], b[1], c[2]};
        for (int k = 0; k < 3; k++)
            if (!(L[k] >= cutoff)) {
                std::ostringstream msg;
                msg << "GrainPairForce: box edge " << k << " = " << L[k] << " sigma is smaller than the cut-off "
                    << cutoff << " sigma";
                throw OpenMMException(msg.str());
            }
        const double s = context.getParameter(strengthName);
        ThreadPool& pool = data->threads;
        const int nt = threadCount(pool);
        wrapAndMeasure(x, L, pool, nt);
        if (needsRebuild(L))
            rebuild(x, L, pool, nt);
        auto run = [&](const auto& pair) {
            return runBuffered(pool, buffers, energies, ranges, f, includeForces, [&](std::vector<Vec3>& out, int t) {
                return imaged ? computeRows<true>(out, x, L, slices[t], slices[t + 1], pair)
                              : computeRows<false>(out, w, L, slices[t], slices[t + 1], pair);
            });
        };
        const double rc2 = cutoff * cutoff;
        if (kind == KIND_LJ) {
            const double eps = context.getParameter(epsilonName);
            const double e = run(LJPair{rc2, sigma * sigma, shift, 24.0 * eps * s});
            return includeEnergy ? 4.0 * eps * s * e : 0.0;
        }
        if (kind == KIND_SOFT) {
            const double e = run(SoftPair{rc2, 1.0 / cutoff, s * k});
            return includeEnergy ? e : 0.0;
        }
        if ((int) owner->state.size() != n)
            throw OpenMMException("GrainPairForce: the state has " + std::to_string(owner->state.size()) +
                                  " values, the force " + std::to_string(n) + " particles");
        const double* h = owner->state.data();
        const double e = kind == KIND_HISTORY ? run(HistoryPair{h, rc2, r0, cutoff - r0, s * k})
                                              : run(BridgePair{h, rc2, r0, lb, gc, e0, s * k});
        return includeEnergy ? e : 0.0;
    }

    // The kinds whose pair term reads a per-bead state.
    static bool hasState(int kind) { return kind == KIND_HISTORY || kind == KIND_BRIDGE; }

    // Willett's G(S) (the antiderivative of 1/(1 + a S + b S^2)).
    static double bridgeG(double S) {
        const double q = std::sqrt(4.0 * WILLETT_B - WILLETT_A * WILLETT_A);
        return 2.0 / q * std::atan((2.0 * WILLETT_B * S + WILLETT_A) / q);
    }

    // Pair terms: add the pair's energy to e and set ff (the force on j is ff (x_j - x_i)); false
    // beyond the cut-off or where the pair term vanishes. LJ's energy is in units of 4 eps s.
    struct LJPair {
        double rc2, sig2, shift, fscale;
        bool operator()(double r2, int, int, double& e, double& ff) const {
            if (r2 >= rc2)
                return false;
            const double inv = 1.0 / r2, ir2 = sig2 * inv, sr6 = ir2 * ir2 * ir2;  // one division per pair
            e += sr6 * sr6 - sr6 - shift;
            ff = fscale * (2.0 * sr6 * sr6 - sr6) * inv;
            return true;
        }
    };
    struct HistoryPair {
        const double* h;
        double rc2, r0, width, scale;  // scale = s k
        bool operator()(double r2, int i, int j, double& e, double& ff) const {
            const double c = 0.5 * (h[i] + h[j]);
            if (r2 >= rc2 || c == 0.0)
                return false;
            const double r = std::sqrt(r2);
            if (r <= r0) {
                e -= scale * c;
                ff = 0.0;
                return true;
            }
            const double x = (r - r0) / width, q = 1.0 - x * x;
            e -= scale * c * q * q;
            ff = -4.0 * scale * c * x * q / (width * r);
            return true;
        }
    };
    struct SoftPair {
        double rc2, invRc, scale;  // scale = s k
        bool operator()(double r2, int, int, double& e, double& ff) const {
            if (r2 >= rc2)
                return false;
            const double r = std::sqrt(r2), q = 1.0 - r * invRc;
            e += scale * q * q;
            ff = 2.0 * scale * q * invRc / r;
            return true;
        }
    };
    struct BridgePair {
        const double* wet;
        double rc2, r0, lb, gc, e0, scale;  // gc = G(S_c), e0 = lb (G(S_c) - G(0)), scale = s k
        bool operator()(double r2, int i, int j, double& e, double& ff) const {
            const double c = wet[i] * wet[j];
            if (r2 >= rc2 || c == 0.0)
                return false;
            const double r = std::sqrt(r2);
            if (r <= r0) {
                e -= scale * c * (e0 + (r0 - r));
                ff = -scale * c / r;
                return true;
            }
            const double S = (r - r0) / lb;
            e -= scale * c * lb * (gc - bridgeG(S));
            ff = -scale * c / ((1.0 + WILLETT_A * S + WILLETT_B * S * S) * r);
            return true;
        }
    };


private:
    // Wrapped positions w (in [0, L)) and the two largest non-affine displacements since the last build.
    void wrapAndMeasure(const std::vector<Vec3>& x, const double L[3], ThreadPool& pool, int nt) {
        w.resize(n);
        maxDisp2.assign(2 * nt, 0.0);
        parallelFor(pool, nt, [&](ThreadPool&, int t) {
            const auto [lo, hi] = threadRange(n, t, nt);
            double m1 = 0.0, m2 = 0.0;
            for (int i = lo; i < hi; i++) {
                double d2 = 0.0;
                for (int k = 0; k < 3; k++) {
                    const double u = x[i][k] / L[k];
                    w[i][k] = (u - std::floor(u)) * L[k];
                    if (built) {
                        const double dk = (u - image[i][k] - frac0[i][k]) * L[k];
                        d2 += dk * dk;
                    }
                }
                if (d2 > m1) {
                    m2 = m1;
                    m1 = d2;
                } else if (d2 > m2) {
                    m2 = d2;
                }
            }
            maxDisp2[2 * t] = m1;
            maxDisp2[2 * t + 1] = m2;
        });
        // A blown-up run (NaN or infinite positions) would index cells out of range: stop it here.
        for (int i = 0; i < n; i++)
            if (!std::isfinite(x[i][0]) || !std::isfinite(x[i][1]) || !std::isfinite(x[i][2])) {
                std::ostringstream msg;
                msg << "GrainPairForce: particle " << i << " has a non-finite position (the simulation blew up)";
                throw OpenMMException(msg.str());
            }
    }

    bool needsRebuild(const double L[3]) {
        if (!built)
            return true;
        // a pair's distance changed by at most the sum of the two largest displacements
        double lambda = 1.0;
        for (int k = 0; k < 3; k++)
            lambda = std::min(lambda, L[k] / L0[k]);
        std::partial_sort(maxDisp2.begin(), maxDisp2.begin() + 2, maxDisp2.end(), std::greater<double>());
        const double margin = lambda * (cutoff + skin) - cutoff;
        return margin <= 0.0 || std::sqrt(maxDisp2[0]) + std::sqrt(maxDisp2[1]) > margin;
    }

    static double minImage(double d, double Lk) {
        return d > 0.5 * Lk ? d - Lk : (d < -0.5 * Lk ? d + Lk : d);
    }

    // Verlet list of the non-excluded pairs closer than cutoff + skin: row i holds its partners
    // j > i, sorted. Cell list with cells at least rl/2 wide (members in index order, their wrapped
    // coordinates stored cell by cell): row i scans the 5 x 5 x 5 cells around bead i, skipping those
    // farther than rl from it (about half); along an edge with fewer than 5 cells it takes each cell
    // once, unpruned, so no pair is seen twice. Rows are built in parallel over slices of i,
    // exclusions checked in O(1) by stamping i's excluded partners; the list does not depend on the
    // thread count.
    void rebuild(const std::vector<Vec3>& x, const double L[3], ThreadPool& pool, int nt) {
        const double rl = cutoff + skin, rl2 = rl * rl;
        image.resize(n);
        frac0.resize(n);
        for (int i = 0; i < n; i++)
            for (int k = 0; k < 3; k++) {
                const double u = x[i][k] / L[k];
                image[i][k] = std::floor(u);
                frac0[i][k] = u - image[i][k];
            }
        for (int k = 0; k < 3; k++)
            L0[k] = L[k];
        imaged = L[0] < 2.0 * rl || L[1] < 2.0 * rl || L[2] < 2.0 * rl;
        if (imaged)
            return rebuildImaged(L, pool, nt);
        shiftCode.clear();
        int nc[3];
        double cw[3];
        std::vector<int> cellIdx;
        fillCells(L, rl, nc, cw, cellIdx);
        threadRows.resize(nt);
        threadCounts.resize(nt);
        stamps.resize(nt);
        parallelFor(pool, nt, [&](ThreadPool&, int t) {
            const auto [lo, hi] = threadRange(n, t, nt);
            std::vector<int>& out = threadRows[t];
            std::vector<int>& counts = threadCounts[t];
            std::vector<int>& stamp = stamps[t];
            size_t used = 0;
            out.resize(std::max<size_t>(out.capacity(), 64 * (size_t) (hi - lo)));
            counts.assign(hi - lo, 0);
            stamp.assign(n, -1);
            const double invL[3] = {1.0 / L[0], 1.0 / L[1], 1.0 / L[2]};
            int cells[3][5], shifts[3][5];  // shifts: the box crossings to reach that cell (5+ cells)
            double gap2[3][5];  // squared distance from bead i to that slab of cells along the edge
            int ncand[3];
            // With 5 or more cells along every edge each candidate's minimum image is its cell's
            // (a partner lies within rl <= L/2): shifted by the cell's crossings, not rounded.
            const bool rounded = nc[0] < 5 || nc[1] < 5 || nc[2] < 5;
            for (int i = lo; i < hi; i++) {
                for (int e = exStart[i]; e < exStart[i + 1]; e++)
                    stamp[exList[e]] = i;
                const Vec3 wi = w[i];
                const int gi = grainKey[i];  // LJ: the bead's own index (never a partner's)
                for (int k = 0; k < 3; k++) {
                    const int c = cellIdx[3 * i + k];
                    if (nc[k] >= 5) {  // offsets -2..2, each a distinct cell
                        const double f = wi[k] - c * cw[k];
                        for (int o = -2; o <= 2; o++) {
                            const double g = o > 0 ? o * cw[k] - f : (o < 0 ? f + (-o - 1) * cw[k] : 0.0);
                            cells[k][o + 2] = (c + o + nc[k]) % nc[k];
                            shifts[k][o + 2] = c + o < 0 ? -1 : (c + o >= nc[k] ? 1 : 0);
                            gap2[k][o + 2] = g > 0.0 ? g * g : 0.0;
                        }
                        ncand[k] = 5;
                    } else {  // few cells along this edge: all of them, unpruned
                        for (int o = 0; o < nc[k]; o++) {
                            cells[k][o] = o;
                            shifts[k][o] = 0;
                            gap2[k][o] = 0.0;
                        }
                        ncand[k] = nc[k];
                    }
                }
                const size_t rowBegin = used;
                for (int a = 0; a < ncand[0]; a++)
                    for (int b = 0; b < ncand[1]; b++) {
                        const double gab = gap2[0][a] + gap2[1][b];
                        if (gab >= rl2)
                            continue;
                        // the z cells within rl of bead i: a run of positions around the centre (the
                        // gaps grow away from it), so one or, across the box's face, two runs of
                        // consecutive cells, whose members lie one after another in the cell list
                        int p0 = 0, p1 = ncand[2] - 1;
                        while (gab + gap2[2][p0] >= rl2)
                            p0++;
                        while (gab + gap2[2][p1] >= rl2)
                            p1--;
                        const int col = (cells[0][a] * nc[1] + cells[1][b]) * nc[2];
                        const int z0 = cells[2][p0], z1 = cells[2][p1];
                        // (first cell, last cell, z crossings): a wrapped run's low cells lie one box further up
                        const int runs[2][3] = {{z0, z0 <= z1 ? z1 : nc[2] - 1, shifts[2][p0]},
                                                {0, z0 <= z1 ? -1 : z1, shifts[2][p0] + 1}};
                        for (const auto& run : runs) {
                            if (run[1] < run[0])
                                continue;
                            const int q0 = cellStart[col + run[0]], q1 = cellStart[col + run[1] + 1];
                            if (used + (q1 - q0) > out.size())
                                out.resize(2 * (used + (q1 - q0)));
                            int* dst = out.data();
                            const double off[3] = {shifts[0][a] * L[0] - wi[0], shifts[1][b] * L[1] - wi[1],
                                                   run[2] * L[2] - wi[2]};
                            // branch-free: acceptance of a candidate is a coin flip for the predictor
                            if (!rounded) {
                                for (int q = q0; q < q1; q++) {
                                    const int j = members[q];
                                    const double dx = cellW[q][0] + off[0], dy = cellW[q][1] + off[1], dz = cellW[q][2] + off[2];
                                    const double r2 = dx * dx + dy * dy + dz * dz;
                                    dst[used] = j;
                                    used += (size_t) ((j > i) & (r2 < rl2) & (stamp[j] != i) & (grainKey[j] != gi));
                                }
                                continue;
                            }
                            for (int q = q0; q < q1; q++) {
                                const int j = members[q];
                                double r2 = 0.0;
                                for (int k = 0; k < 3; k++) {
                                    double d = cellW[q][k] - wi[k];
                                    d -= L[k] * std::nearbyint(d * invL[k]);
                                    r2 += d * d;
                                }
                                dst[used] = j;
                                used += (size_t) ((j > i) & (r2 < rl2) & (stamp[j] != i) & (grainKey[j] != gi));
                            }
                        }
                    }
                std::sort(out.begin() + rowBegin, out.begin() + used);
                counts[i - lo] = (int) (used - rowBegin);
            }
            out.resize(used);
        });
        start.assign(n + 1, 0);
        neighbours.clear();
        for (int t = 0; t < nt; t++) {
            const int lo = threadRange(n, t, nt).first;
            for (size_t r = 0; r < threadCounts[t].size(); r++)
                start[lo + r + 1] = start[lo + r] + threadCounts[t][r];
            neighbours.insert(neighbours.end(), threadRows[t].begin(), threadRows[t].end());
        }
        finishBuild();
    }

    // The build's cell list: nc cells per edge, each at least rl/2 wide (partners lie within two
    // cells along an edge), of the beads' build-time fractional coordinates; cellIdx (3 n): each
    // bead's cell per edge; members (index order within a cell) and their wrapped positions cellW.
    void fillCells(const double L[3], double rl, int nc[3], double cw[3], std::vector<int>& cellIdx) {
        for (int k = 0; k < 3; k++) {
            nc[k] = std::max(1, (int) std::floor(2.0 * L[k] / rl));
            cw[k] = L[k] / nc[k];
        }
        const int ncell = nc[0] * nc[1] * nc[2];
        cellOf.resize(n);
        cellStart.assign(ncell + 1, 0);
        cellIdx.assign(3 * n, 0);
        for (int i = 0; i < n; i++) {
            for (int k = 0; k < 3; k++)
                cellIdx[3 * i + k] = std::min(nc[k] - 1, (int) (frac0[i][k] * nc[k]));
            cellOf[i] = (cellIdx[3 * i] * nc[1] + cellIdx[3 * i + 1]) * nc[2] + cellIdx[3 * i + 2];
            cellStart[cellOf[i] + 1]++;
        }
        for (int q = 0; q < ncell; q++)
            cellStart[q + 1] += cellStart[q];
        members.resize(n);
        cellW.resize(n);
        std::vector<int> fill(cellStart.begin(), cellStart.end() - 1);
        for (int i = 0; i < n; i++) {  // increasing i: members of a cell in index order
            const int slot = fill[cellOf[i]]++;
            members[slot] = i;
            cellW[slot] = w[i];
        }
    }

    void finishBuild() {
        slicesFor();  // work slices of about equal pair counts (rows stay whole)
        built = true;
        numBuilds++;
        totalBuilds++;
        lastListSize = start[n];
    }

    // An image shift: 10 bits per edge, offset by 512 (|S_k| < 512 box lengths).
    static constexpr int SHIFT_BITS = 10, SHIFT_OFF = 1 << (SHIFT_BITS - 1), SHIFT_MASK = (1 << SHIFT_BITS) - 1;

    // The list with image shifts (a box edge below 2 rl): every (j, S) with j > i, or j == i and
    // S > 0 (a bead's own images, each pair of images once), closer than rl and not the excluded
    // image of an excluded pair. Rows sorted by (j, S). Along each edge bead i scans the cell
    // offsets -m..m, m = floor(rl / cw) + 1, wrapped onto the nc cells with the shift that crosses
    // the box; slabs farther than rl are dropped.
    void rebuildImaged(const double L[3], ThreadPool& pool, int nt) {
        const double rl = cutoff + skin, rl2 = rl * rl;
        int nc[3], m[3];
        double cw[3];
        std::vector<int> cellIdx;
        fillCells(L, rl, nc, cw, cellIdx);
        for (int k = 0; k < 3; k++)
            m[k] = (int) std::floor(rl / cw[k]) + 1;
        std::vector<int> cellImg(3 * n);  // build-time images floor(x / L), cell by cell
        for (int q = 0; q < n; q++)
            for (int k = 0; k < 3; k++)
                cellImg[3 * q + k] = (int) image[members[q]][k];
        keyRows.resize(nt);
        threadCounts.resize(nt);
        stamps.resize(nt);
        std::vector<int> overflow(nt, 0);
        parallelFor(pool, nt, [&](ThreadPool&, int t) {
            const auto [lo, hi] = threadRange(n, t, nt);
            std::vector<uint64_t>& out = keyRows[t];
            std::vector<int>& counts = threadCounts[t];
            std::vector<int>& stamp = stamps[t];
            size_t used = 0;
            out.resize(std::max<size_t>(out.capacity(), 64 * (size_t) (hi - lo)));
            counts.assign(hi - lo, 0);
            stamp.assign(n, -1);
            std::vector<int> cells[3], shifts[3];
            std::vector<double> gap2[3];
            int bad = 0;
            for (int i = lo; i < hi; i++) {
                for (int e = exStart[i]; e < exStart[i + 1]; e++)
                    stamp[exList[e]] = i;
                const Vec3 wi = w[i];
                const int ii[3] = {(int) image[i][0], (int) image[i][1], (int) image[i][2]};
                const int gi = grainKey[i];
                for (int k = 0; k < 3; k++) {
                    cells[k].clear();
                    shifts[k].clear();
                    gap2[k].clear();
                    const int c = cellIdx[3 * i + k];
                    const double f = wi[k] - c * cw[k];
                    for (int o = -m[k]; o <= m[k]; o++) {
                        const double g = o > 0 ? o * cw[k] - f : (o < 0 ? f + (-o - 1) * cw[k] : 0.0);
                        if (g > 0.0 && g * g >= rl2)
                            continue;
                        const int co = c + o;
                        const int sh = (int) std::floor((double) co / nc[k]);
                        cells[k].push_back(co - sh * nc[k]);
                        shifts[k].push_back(sh);
                        gap2[k].push_back(g > 0.0 ? g * g : 0.0);
                    }
                }
                const size_t rowBegin = used;
                for (size_t a = 0; a < cells[0].size(); a++)
                    for (size_t b = 0; b < cells[1].size(); b++) {
                        const double gab = gap2[0][a] + gap2[1][b];
                        if (gab >= rl2)
                            continue;
                        for (size_t c = 0; c < cells[2].size(); c++) {
                            if (gab + gap2[2][c] >= rl2)
                                continue;
                            const int sh[3] = {shifts[0][a], shifts[1][b], shifts[2][c]};
                            const double off[3] = {sh[0] * L[0] - wi[0], sh[1] * L[1] - wi[1], sh[2] * L[2] - wi[2]};
                            // the shift in raw positions, r_ij = x_j - x_i + sr L: sr = sh - img_j + img_i
                            const int base[3] = {sh[0] + ii[0], sh[1] + ii[1], sh[2] + ii[2]};
                            const int sPositive = sh[0] > 0 || (sh[0] == 0 && (sh[1] > 0 || (sh[1] == 0 && sh[2] > 0)));
                            const int oc = (cells[0][a] * nc[1] + cells[1][b]) * nc[2] + cells[2][c];
                            const int q0 = cellStart[oc], q1 = cellStart[oc + 1];
                            if (used + (q1 - q0) > out.size())
                                out.resize(2 * (used + (q1 - q0)));
                            uint64_t* dst = out.data();
                            // branch-free, as the minimum-image build: acceptance is a coin flip for the predictor
                            for (int q = q0; q < q1; q++) {
                                const int j = members[q];
                                double r2 = 0.0;
                                for (int k = 0; k < 3; k++) {
                                    const double d = cellW[q][k] + off[k];
                                    r2 += d * d;
                                }
                                const int s0 = base[0] - cellImg[3 * q], s1 = base[1] - cellImg[3 * q + 1],
                                          s2 = base[2] - cellImg[3 * q + 2];
                                // its grain's image; history / bridge / soft: any image of its own grain
                                const int excluded = ((stamp[j] == i) & ((s0 | s1 | s2) == 0)) | (interOnly & (grainKey[j] == gi));
                                const int ok = ((j > i) | ((j == i) & sPositive)) & (r2 < rl2) & !excluded;
                                bad |= ok & (((unsigned) (s0 + SHIFT_OFF) | (unsigned) (s1 + SHIFT_OFF) |
                                              (unsigned) (s2 + SHIFT_OFF)) > (unsigned) SHIFT_MASK);
                                dst[used] = ((uint64_t) j << 32) | (uint64_t) ((s0 + SHIFT_OFF) & SHIFT_MASK) |
                                            ((uint64_t) ((s1 + SHIFT_OFF) & SHIFT_MASK) << SHIFT_BITS) |
                                            ((uint64_t) ((s2 + SHIFT_OFF) & SHIFT_MASK) << (2 * SHIFT_BITS));
                                used += (size_t) ok;
                            }
                        }
                    }
                std::sort(out.begin() + rowBegin, out.begin() + used);
                counts[i - lo] = (int) (used - rowBegin);
            }
            out.resize(used);
            overflow[t] = bad;
        });
        for (int t = 0; t < nt; t++)
            if (overflow[t])
                throw OpenMMException("GrainPairForce: a pair's image shift exceeds the list's range (beads "
                                      "more than 500 box lengths apart in raw positions: did the simulation blow up?)");
        start.assign(n + 1, 0);
        neighbours.clear();
        shiftCode.clear();
        for (int t = 0; t < nt; t++) {
            const int lo = threadRange(n, t, nt).first;
            for (size_t r = 0; r < threadCounts[t].size(); r++)
                start[lo + r + 1] = start[lo + r] + threadCounts[t][r];
            for (uint64_t key : keyRows[t]) {
                neighbours.push_back((int) (key >> 32));
                shiftCode.push_back((uint32_t) key);
            }
        }
        finishBuild();
    }

    // SLICES slices of rows (fixed, whatever the thread count) and the beads each writes: its rows
    // and their neighbours.
    void slicesFor() {
        slices.assign(SLICES + 1, n);
        slices[0] = 0;
        int i = 0;
        for (int t = 1; t < SLICES; t++) {
            const long long target = (long long) start[n] * t / SLICES;
            while (i < n && start[i] < target)
                i++;
            slices[t] = i;
        }
        ranges.assign(SLICES, {0, 0});
        for (int t = 0; t < SLICES; t++) {
            int hi = slices[t + 1];
            for (int p = start[slices[t]]; p < start[slices[t + 1]]; p++)
                hi = std::max(hi, neighbours[p] + 1);
            ranges[t] = {slices[t], hi};
        }
    }

    // Row i's partners from p0 on, one at a time: the pair terms added to e, the forces on the
    // partners to out, row i's own sum to f. Imaged: r_ij = x_j - x_i + S L from the raw positions
    // pos and the list's shift codes; else the minimum image of the wrapped positions pos.
    template <bool Imaged, class Pair>
    void rowScalar(std::vector<Vec3>& out, const std::vector<Vec3>& pos, const double L[3], int i, int p0,
                   const Pair& pair, double& e, double f[3]) const {
        const Vec3 pi = pos[i];
        for (int p = p0; p < start[i + 1]; p++) {
            const int j = neighbours[p];
            double dx, dy, dz;
            if constexpr (Imaged) {
                const uint32_t code = shiftCode[p];
                dx = pos[j][0] - pi[0] + (double) ((int) (code & SHIFT_MASK) - SHIFT_OFF) * L[0];
                dy = pos[j][1] - pi[1] + (double) ((int) ((code >> SHIFT_BITS) & SHIFT_MASK) - SHIFT_OFF) * L[1];
                dz = pos[j][2] - pi[2] + (double) ((int) ((code >> (2 * SHIFT_BITS)) & SHIFT_MASK) - SHIFT_OFF) * L[2];
            } else {
                dx = minImage(pos[j][0] - pi[0], L[0]);
                dy = minImage(pos[j][1] - pi[1], L[1]);
                dz = minImage(pos[j][2] - pi[2], L[2]);
            }
            const double r2 = dx * dx + dy * dy + dz * dz;
            double ff;
            if (!pair(r2, i, j, e, ff))
                continue;
            out[j][0] += dx * ff;
            out[j][1] += dy * ff;
            out[j][2] += dz * ff;
            f[0] -= dx * ff;
            f[1] -= dy * ff;
            f[2] -= dz * ff;
        }
    }

    // The forces of rows i0..i1 (see rowScalar; the LJ rows four partners at a time where AVX2 is).
    template <bool Imaged, class Pair>
    double computeRows(std::vector<Vec3>& out, const std::vector<Vec3>& pos, const double L[3], int i0, int i1,
                       const Pair& pair) const {
#if defined(__AVX2__) && defined(__FMA__)
        if constexpr (std::is_same_v<Pair, LJPair>)
            return computeSliceLJ4<Imaged>(out, pos, L, i0, i1, pair);
#endif
        double e = 0.0;
        for (int i = i0; i < i1; i++) {
            double f[3] = {0.0, 0.0, 0.0};
            rowScalar<Imaged>(out, pos, L, i, start[i], pair, e, f);
            out[i][0] += f[0];
            out[i][1] += f[1];
            out[i][2] += f[2];
        }
        return e;
    }

#if defined(__AVX2__) && defined(__FMA__)
    static __m256d minImage4(__m256d d, __m256d Lk, __m256d hLk, __m256d mhLk) {
        d = _mm256_sub_pd(d, _mm256_and_pd(_mm256_cmp_pd(d, hLk, _CMP_GT_OQ), Lk));
        return _mm256_add_pd(d, _mm256_and_pd(_mm256_cmp_pd(d, mhLk, _CMP_LT_OQ), Lk));
    }

    static double sum4(__m256d v) {
        alignas(32) double b[4];
        _mm256_store_pd(b, v);
        return (b[0] + b[1]) + (b[2] + b[3]);
    }

    // x, y, z of beads js[0..3] of the (n, 3) array P as three vectors (masked loads: nothing read
    // past a bead's three doubles).
    static void load4(const double* P, const int* js, __m256d& X, __m256d& Y, __m256d& Z) {
        const __m256i m3 = _mm256_set_epi64x(0, -1, -1, -1);
        const __m256d r0 = _mm256_maskload_pd(P + 3 * js[0], m3), r1 = _mm256_maskload_pd(P + 3 * js[1], m3);
        const __m256d r2 = _mm256_maskload_pd(P + 3 * js[2], m3), r3 = _mm256_maskload_pd(P + 3 * js[3], m3);
        const __m256d t0 = _mm256_unpacklo_pd(r0, r1), t1 = _mm256_unpackhi_pd(r0, r1);  // x0 x1 z0 z1, y0 y1 0 0
        const __m256d t2 = _mm256_unpacklo_pd(r2, r3), t3 = _mm256_unpackhi_pd(r2, r3);
        X = _mm256_permute2f128_pd(t0, t2, 0x20), Y = _mm256_permute2f128_pd(t1, t3, 0x20);
        Z = _mm256_permute2f128_pd(t0, t2, 0x31);
    }

    // The LJ rows four partners at a time (AVX2 + FMA): LJPair's formulas lane by lane, the forces
    // on the partners added in the list's order, row i's own sum and the energy over four lanes (so
    // the last bits differ from the scalar loop's; the slices, and so any thread count, are the same).
    // Imaged: r_ij = x_j - x_i + S L from the raw positions P and the list's shift codes; else the
    // minimum image of the wrapped positions.
    template <bool Imaged>
    double computeSliceLJ4(std::vector<Vec3>& out, const std::vector<Vec3>& pos, const double L[3], int i0, int i1,
                           const LJPair& pr) const {
        const double* P = reinterpret_cast<const double*>(pos.data());
        double* O = reinterpret_cast<double*>(out.data());
        __m256d Lv[3], hL[3], mhL[3];
        for (int k = 0; k < 3; k++)
            Lv[k] = _mm256_set1_pd(L[k]), hL[k] = _mm256_set1_pd(0.5 * L[k]), mhL[k] = _mm256_set1_pd(-0.5 * L[k]);
        const __m256d zero = _mm256_setzero_pd(), one = _mm256_set1_pd(1.0), two = _mm256_set1_pd(2.0);
        const __m256d rc2 = _mm256_set1_pd(pr.rc2), sig2 = _mm256_set1_pd(pr.sig2);
        const __m256d shift = _mm256_set1_pd(pr.shift), fs = _mm256_set1_pd(pr.fscale);
        const __m128i smask = _mm_set1_epi32(SHIFT_MASK), soff = _mm_set1_epi32(SHIFT_OFF);
        __m256d ev = zero;
        double e = 0.0;
        alignas(32) double gx[4], gy[4], gz[4];
        alignas(16) int js[4];
        for (int i = i0; i < i1; i++) {
            const __m256d xi = _mm256_set1_pd(P[3 * i]), yi = _mm256_set1_pd(P[3 * i + 1]), zi = _mm256_set1_pd(P[3 * i + 2]);
            __m256d fx4 = zero, fy4 = zero, fz4 = zero;
            int p = start[i];
            const int pe = start[i + 1];
            for (; p + 4 <= pe; p += 4) {
                _mm_store_si128(reinterpret_cast<__m128i*>(js), _mm_loadu_si128(reinterpret_cast<const __m128i*>(&neighbours[p])));
                __m256d dx, dy, dz;
                load4(P, js, dx, dy, dz);
                dx = _mm256_sub_pd(dx, xi), dy = _mm256_sub_pd(dy, yi), dz = _mm256_sub_pd(dz, zi);
                if constexpr (Imaged) {
                    const __m128i c = _mm_loadu_si128(reinterpret_cast<const __m128i*>(&shiftCode[p]));
                    const __m128i sx = _mm_sub_epi32(_mm_and_si128(c, smask), soff);
                    const __m128i sy = _mm_sub_epi32(_mm_and_si128(_mm_srli_epi32(c, SHIFT_BITS), smask), soff);
                    const __m128i sz = _mm_sub_epi32(_mm_and_si128(_mm_srli_epi32(c, 2 * SHIFT_BITS), smask), soff);
                    dx = _mm256_fmadd_pd(_mm256_cvtepi32_pd(sx), Lv[0], dx);
                    dy = _mm256_fmadd_pd(_mm256_cvtepi32_pd(sy), Lv[1], dy);
                    dz = _mm256_fmadd_pd(_mm256_cvtepi32_pd(sz), Lv[2], dz);
                } else {
                    dx = minImage4(dx, Lv[0], hL[0], mhL[0]), dy = minImage4(dy, Lv[1], hL[1], mhL[1]);
                    dz = minImage4(dz, Lv[2], hL[2], mhL[2]);
                }
                const __m256d r2 = _mm256_fmadd_pd(dx, dx, _mm256_fmadd_pd(dy, dy, _mm256_mul_pd(dz, dz)));
                const __m256d in = _mm256_cmp_pd(r2, rc2, _CMP_LT_OQ);
                if (_mm256_movemask_pd(in) == 0)
                    continue;
                const __m256d inv = _mm256_div_pd(one, r2), ir2 = _mm256_mul_pd(sig2, inv);
                const __m256d sr6 = _mm256_mul_pd(_mm256_mul_pd(ir2, ir2), ir2), sr12 = _mm256_mul_pd(sr6, sr6);
                ev = _mm256_add_pd(ev, _mm256_and_pd(in, _mm256_sub_pd(_mm256_sub_pd(sr12, sr6), shift)));
                const __m256d ff = _mm256_and_pd(in, _mm256_mul_pd(_mm256_mul_pd(fs, _mm256_fmsub_pd(two, sr12, sr6)), inv));
                const __m256d ax = _mm256_mul_pd(dx, ff), ay = _mm256_mul_pd(dy, ff), az = _mm256_mul_pd(dz, ff);
                fx4 = _mm256_sub_pd(fx4, ax), fy4 = _mm256_sub_pd(fy4, ay), fz4 = _mm256_sub_pd(fz4, az);
                _mm256_store_pd(gx, ax), _mm256_store_pd(gy, ay), _mm256_store_pd(gz, az);
                for (int l = 0; l < 4; l++) {
                    double* o = O + 3 * js[l];
                    o[0] += gx[l], o[1] += gy[l], o[2] += gz[l];
                }
            }
            double f[3] = {sum4(fx4), sum4(fy4), sum4(fz4)};
            rowScalar<Imaged>(out, pos, L, i, p, pr, e, f);  // the row's last partners
            out[i][0] += f[0], out[i][1] += f[1], out[i][2] += f[2];
        }
        return e + sum4(ev);
    }
#endif

    int n = 0, numBuilds = 0, kind = KIND_LJ;  // numBuilds: of this kernel
    bool built = false, imaged = false, interOnly = false;  // imaged: the list holds image shifts (shiftCode)
    const GrainPairForce* owner = nullptr;  // history / bridge: the state is read from it
    std::vector<int> grainKey;  // interOnly: each bead's grain; LJ: its index
    double k = 0.0, r0 = 0.0, lb = 1.0, gc = 0.0, e0 = 0.0;  // bridge: G(S_c), lb (G(S_c) - G(0))
    std::vector<uint32_t> shiftCode;
    std::vector<std::vector<uint64_t>> keyRows;
    double sigma = 1.0, cutoff = 2.5, skin = 0.1, shift = 0.0;
    double L0[3] = {0.0, 0.0, 0.0};
    std::string strengthName, epsilonName;
    std::vector<int> exStart, exList, start, neighbours, slices;
    SliceRanges ranges;  // beads each work slice writes
    std::vector<int> cellOf, cellStart, members;  // the list build's cell list
    std::vector<Vec3> cellW;
    std::vector<std::vector<int>> threadRows, threadCounts, stamps;
    std::vector<Vec3> w, image, frac0;
    std::vector<std::vector<Vec3>> buffers;
    std::vector<double> energies;
    std::vector<double> maxDisp2;
};

class GrainPairForceImpl : public ForceImpl {
public:
    explicit GrainPairForceImpl(const GrainPairForce& owner) : owner(owner) {}
    void initialize(ContextImpl& context) override {
        if (owner.numParticles != context.getSystem().getNumParticles())
            throw OpenMMException("GrainPairForce: numParticles differs from the System's");
        kernel = context.getPlatform().createKernel(PAIR_KERNEL_NAME, context);
        kernel.getAs<CalcGrainPairKernel>().initialize(owner);
    }
    const Force& getOwner() const override { return owner; }
    void updateContextState(ContextImpl&, bool&) override {}
    double calcForcesAndEnergy(ContextImpl& context, bool includeForces, bool includeEnergy, int groups) override {
        if ((groups & (1 << owner.getForceGroup())) == 0)
            return 0.0;
        return kernel.getAs<CalcGrainPairKernel>().execute(context, includeForces, includeEnergy);
    }
    std::map<std::string, double> getDefaultParameters() override {
        if (owner.kind != KIND_LJ)
            return {{owner.strengthName, owner.strength}};
        return {{owner.strengthName, owner.strength}, {owner.epsilonName, owner.epsilon}};
    }
    std::vector<std::string> getKernelNames() override { return {PAIR_KERNEL_NAME}; }
private:
    const GrainPairForce& owner;
    Kernel kernel;
};

ForceImpl* GrainPairForce::createImpl() const { return new GrainPairForceImpl(*this); }

class GrainPairKernelFactory : public KernelFactory {
public:
    KernelImpl* createKernelImpl(std::string name, const Platform& platform, ContextImpl&) const override {
        if (name == PAIR_KERNEL_NAME)
            return new CalcGrainPairKernel(name, platform);
        throw OpenMMException("riceomm GrainPairForce: unknown kernel " + name);
    }
};

// Serialised form: <Force type="RiceommGrainPairForce" version="1" forceGroup name numParticles
//   epsilon sigma cutoff strength skin strengthName epsilonName exclusions="i j i j ..."/>;
// version 2 (the history, bridge and soft kinds) adds kind k r0 lb grain="g g ..." state="v v ..."
// (the soft kind: state="", r0 and lb unused).
static std::vector<double> parseNumbers(const std::string& text, const char* what) {
    std::vector<double> out;
    const char* p = text.c_str();
    char* end = nullptr;
    while (true) {
        const double v = std::strtod(p, &end);
        if (end == p)
            break;
        out.push_back(v);
        p = end;
    }
    while (*p == ' ')
        p++;
    if (*p != '\0')
        throw OpenMMException(std::string("RiceommGrainPairForce: unreadable ") + what);
    return out;
}

template <class T>
static std::string joinNumbers(const std::vector<T>& v) {
    std::ostringstream out;
    out.precision(17);
    for (const T& x : v)
        out << x << ' ';
    return out.str();
}

class GrainPairForceProxy : public SerializationProxy {
public:
    GrainPairForceProxy() : SerializationProxy("RiceommGrainPairForce") {}
    void serialize(const void* object, SerializationNode& node) const override {
        const auto& f = *reinterpret_cast<const GrainPairForce*>(object);
        node.setIntProperty("version", f.kind == KIND_LJ ? 1 : 2);
        node.setIntProperty("forceGroup", f.getForceGroup());
        node.setStringProperty("name", f.getName());
        node.setIntProperty("numParticles", f.numParticles);
        node.setDoubleProperty("epsilon", f.epsilon);
        node.setDoubleProperty("sigma", f.sigma);
        node.setDoubleProperty("cutoff", f.cutoff);
        node.setDoubleProperty("strength", f.strength);
        node.setDoubleProperty("skin", f.skin);
        node.setStringProperty("strengthName", f.strengthName);
        node.setStringProperty("epsilonName", f.epsilonName);
        std::string ex;
        ex.reserve(f.exclusions.size() * 12);
        for (const auto& p : f.exclusions) {
            ex += std::to_string(p.first);
            ex += ' ';
            ex += std::to_string(p.second);
            ex += ' ';
        }
        node.setStringProperty("exclusions", ex);
        if (f.kind != KIND_LJ) {
            node.setIntProperty("kind", f.kind);
            node.setDoubleProperty("k", f.k);
            node.setDoubleProperty("r0", f.r0);
            node.setDoubleProperty("lb", f.lb);
            node.setStringProperty("grain", joinNumbers(f.grain));
            node.setStringProperty("state", joinNumbers(f.state));
        }
    }
    void* deserialize(const SerializationNode& node) const override {
        const int version = node.getIntProperty("version");
        if (version != 1 && version != 2)
            throw OpenMMException("RiceommGrainPairForce: unsupported version");
        auto* f = new GrainPairForce();
        try {
            f->setForceGroup(node.getIntProperty("forceGroup", 0));
            f->setName(node.getStringProperty("name", "GrainPairs"));
            f->numParticles = node.getIntProperty("numParticles");
            f->epsilon = node.getDoubleProperty("epsilon");
            f->sigma = node.getDoubleProperty("sigma");
            f->cutoff = node.getDoubleProperty("cutoff");
            f->strength = node.getDoubleProperty("strength", 1.0);
            f->skin = node.getDoubleProperty("skin", 0.1);
            f->strengthName = node.getStringProperty("strengthName", "adhesion_strength");
            f->epsilonName = node.getStringProperty("epsilonName", "adhesion_epsilon");
            if (!(f->sigma > 0.0) || !(f->cutoff > 0.0) || !(f->skin >= 0.0) || f->numParticles < 0)
                throw OpenMMException("RiceommGrainPairForce: sigma and cutoff must be > 0, skin >= 0");
            const std::string& ex = node.getStringProperty("exclusions", "");
            const char* p = ex.c_str();
            char* end = nullptr;
            while (true) {
                const long i = std::strtol(p, &end, 10);
                if (end == p)
                    break;
                p = end;
                const long j = std::strtol(p, &end, 10);
                if (end == p)
                    throw OpenMMException("RiceommGrainPairForce: odd number of exclusion indices");
                p = end;
                f->exclusions.emplace_back((int) i, (int) j);
            }
            if (version == 2) {
                f->kind = node.getIntProperty("kind");
                f->k = node.getDoubleProperty("k");
                f->r0 = node.getDoubleProperty("r0");
                f->lb = node.getDoubleProperty("lb", 1.0);
                for (double g : parseNumbers(node.getStringProperty("grain", ""), "grain"))
                    f->grain.push_back((int) g);
                f->state = parseNumbers(node.getStringProperty("state", ""), "state");
                if (f->kind != KIND_HISTORY && f->kind != KIND_BRIDGE && f->kind != KIND_SOFT)
                    throw OpenMMException("RiceommGrainPairForce: version 2 needs kind 1 (history), 2 (bridge) or 3 (soft)");
                const size_t states = f->kind == KIND_SOFT ? 0 : (size_t) f->numParticles;
                if ((int) f->grain.size() != f->numParticles || f->state.size() != states)
                    throw OpenMMException(f->kind == KIND_SOFT ? "RiceommGrainPairForce: a soft force needs one grain per particle and no state"
                                                               : "RiceommGrainPairForce: grain and state need one value per particle");
            }
        } catch (...) {
            delete f;
            throw;
        }
        return f;
    }
};

int registerGrainPairForce() {
    const int registered = registerOnReferenceAndCpu<GrainPairKernelFactory>(PAIR_KERNEL_NAME);
    SerializationProxy::registerProxy(typeid(GrainPairForce), new GrainPairForceProxy());
    return registered;
}

}  // namespace riceomm

extern "C" long long riceomm_pair_list_builds() { return riceomm::totalBuilds; }
extern "C" long long riceomm_pair_list_size() { return riceomm::lastListSize; }
// Set the per-bead state (n values) of a history or bridge GrainPairForce at `force` (a SWIG
// wrapper's pointer); its Contexts read it at their next evaluation. 0, or -1 for another force or size.
extern "C" int riceomm_pair_force_set_state(void* force, const double* values, int n) {
    auto* f = dynamic_cast<riceomm::GrainPairForce*>(reinterpret_cast<OpenMM::Force*>(force));
    if (f == nullptr || f->kind == riceomm::KIND_LJ || f->kind == riceomm::KIND_SOFT || n != f->numParticles)
        return -1;
    f->state.assign(values, values + n);
    return 0;
}
// 1 when the OpenMM Force at `force` (a SWIG wrapper's pointer) is a GrainPairForce (image shifts).
extern "C" int riceomm_is_grain_pair_force(void* force) {
    return dynamic_cast<riceomm::GrainPairForce*>(reinterpret_cast<OpenMM::Force*>(force)) != nullptr;
}
// Set the per-particle parameters of rows `rows` (n) of the CustomExternalForce at `force` (a SWIG
// wrapper's pointer) to values[k np .. (k + 1) np), np its number of per-particle parameters: what
// setParticleParameters does row by row (the particle index kept), in one call. 0, or -1 for another
// force, a parameter count that differs or a row out of range (nothing set then).
extern "C" int riceomm_external_force_set_parameters(void* force, const int* rows, const double* values, int n,
                                                     int np) {
    auto* f = dynamic_cast<OpenMM::CustomExternalForce*>(reinterpret_cast<OpenMM::Force*>(force));
    if (f == nullptr || np != f->getNumPerParticleParameters())
        return -1;
    for (int k = 0; k < n; k++)
        if (rows[k] < 0 || rows[k] >= f->getNumParticles())
            return -1;
    std::vector<double> old, p(np);
    for (int k = 0; k < n; k++) {
        int particle;
        f->getParticleParameters(rows[k], particle, old);
        p.assign(values + (size_t) k * np, values + (size_t) (k + 1) * np);
        f->setParticleParameters(rows[k], particle, p);
    }
    return 0;
}
