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
// inside the cut-off: with lambda = min_k L_k / L0_k and d the largest displacement, rebuild when
// 2 d > lambda (rc + skin) - rc. So a uniformly compressed box does not force rebuilds.
//
// One kernel serves the Reference and CPU platforms (ReferencePlatform::PlatformData); pairs are
// split in fixed slices over the platform's ThreadPool, a force buffer per thread, summed in a fixed
// order. Built and loaded by riceomm/kernels/plugin.py, created through XmlSerializer.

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

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <map>
#include <sstream>
#include <string>
#include <typeinfo>
#include <utility>
#include <vector>

using namespace OpenMM;

namespace riceomm {

static const char* PAIR_KERNEL_NAME = "CalcRiceommGrainPairForce";
static long long totalBuilds = 0;  // Verlet-list builds in this process (riceomm_pair_list_builds)
static long long lastListSize = 0;  // pairs in the latest list built (riceomm_pair_list_size)

class GrainPairForce : public Force {
public:
    int numParticles = 0;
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
            if (L[k] < 2.0 * cutoff) {
                std::ostringstream msg;
                msg << "GrainPairForce: box edge " << k << " = " << L[k] << " sigma is smaller than twice the cut-off "
                    << cutoff << " sigma";
                throw OpenMMException(msg.str());
            }
        const double s = context.getParameter(strengthName), eps = context.getParameter(epsilonName);
        ThreadPool& pool = data->threads;
        const int nt = pool.getNumThreads();
        buffers.resize(nt);
        wrapAndMeasure(x, L, pool, nt);
        if (needsRebuild(L))
            rebuild(x, L, nt);
        energies.assign(nt, 0.0);
        const double fscale = 24.0 * eps * s;
        pool.execute([&](ThreadPool&, int t) {
            std::vector<Vec3>& out = buffers[t];
            out.assign(n, Vec3());
            energies[t] = computeSlice(out, L, slices[t], slices[t + 1], fscale);
        });
        pool.waitForThreads();
        if (includeForces) {
            pool.execute([&](ThreadPool&, int t) {
                const int lo = (int) ((long long) n * t / nt), hi = (int) ((long long) n * (t + 1) / nt);
                for (int q = 0; q < nt; q++)
                    for (int i = lo; i < hi; i++)
                        f[i] += buffers[q][i];
            });
            pool.waitForThreads();
        }
        double e = 0.0;
        for (int t = 0; t < nt; t++)
            e += energies[t];
        return includeEnergy ? 4.0 * eps * s * e : 0.0;
    }


private:
    // Wrapped positions w (in [0, L)) and the largest non-affine displacement since the last build.
    void wrapAndMeasure(const std::vector<Vec3>& x, const double L[3], ThreadPool& pool, int nt) {
        w.resize(n);
        maxDisp2.assign(nt, 0.0);
        pool.execute([&](ThreadPool&, int t) {
            const int lo = (int) ((long long) n * t / nt), hi = (int) ((long long) n * (t + 1) / nt);
            double m = 0.0;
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
                m = std::max(m, d2);
            }
            maxDisp2[t] = m;
        });
        pool.waitForThreads();
    }

    bool needsRebuild(const double L[3]) const {
        if (!built)
            return true;
        double lambda = 1.0, d2 = 0.0;
        for (int k = 0; k < 3; k++)
            lambda = std::min(lambda, L[k] / L0[k]);
        for (double m : maxDisp2)
            d2 = std::max(d2, m);
        const double margin = lambda * (cutoff + skin) - cutoff;
        return margin <= 0.0 || 2.0 * std::sqrt(d2) > margin;
    }

    bool excluded(int i, int j) const {
        return std::binary_search(exList.begin() + exStart[i], exList.begin() + exStart[i + 1], j);
    }

    static double minImage(double d, double Lk) {
        return d > 0.5 * Lk ? d - Lk : (d < -0.5 * Lk ? d + Lk : d);
    }

    // Verlet list of the non-excluded pairs closer than cutoff + skin, as i-sorted rows (i < j).
    void rebuild(const std::vector<Vec3>& x, const double L[3], int nt) {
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
        std::vector<std::vector<int>> rows(n);
        auto consider = [&](int i, int j) {
            double r2 = 0.0;
            for (int k = 0; k < 3; k++) {
                const double d = minImage(w[j][k] - w[i][k], L[k]);
                r2 += d * d;
            }
            if (r2 < rl2 && !excluded(i, j)) {
                if (i < j)
                    rows[i].push_back(j);
                else
                    rows[j].push_back(i);
            }
        };
        int nc[3];
        for (int k = 0; k < 3; k++)
            nc[k] = (int) std::floor(L[k] / rl);
        if (nc[0] < 3 || nc[1] < 3 || nc[2] < 3) {  // small box: every pair once
            for (int i = 0; i < n; i++)
                for (int j = i + 1; j < n; j++)
                    consider(i, j);
        } else {
            const int ncell = nc[0] * nc[1] * nc[2];
            std::vector<int> cellOf(n), count(ncell + 1, 0), members(n);
            for (int i = 0; i < n; i++) {
                int ck[3];
                for (int k = 0; k < 3; k++)
                    ck[k] = std::min(nc[k] - 1, (int) (frac0[i][k] * nc[k]));
                cellOf[i] = (ck[0] * nc[1] + ck[1]) * nc[2] + ck[2];
                count[cellOf[i] + 1]++;
            }
            for (int q = 0; q < ncell; q++)
                count[q + 1] += count[q];
            std::vector<int> fill(count.begin(), count.end() - 1);
            for (int i = 0; i < n; i++)
                members[fill[cellOf[i]]++] = i;
            for (int cx = 0; cx < nc[0]; cx++)
                for (int cy = 0; cy < nc[1]; cy++)
                    for (int cz = 0; cz < nc[2]; cz++) {
                        const int home = (cx * nc[1] + cy) * nc[2] + cz;
                        for (int ox = -1; ox <= 1; ox++)
                            for (int oy = -1; oy <= 1; oy++)
                                for (int oz = -1; oz <= 1; oz++) {
                                    // half shell: each pair of distinct cells once
                                    if (ox < 0 || (ox == 0 && (oy < 0 || (oy == 0 && oz < 0))))
                                        continue;
                                    const int other = (((cx + ox + nc[0]) % nc[0]) * nc[1] + (cy + oy + nc[1]) % nc[1]) *
                                                          nc[2] + (cz + oz + nc[2]) % nc[2];
                                    const bool same = other == home;
                                    for (int p = count[home]; p < count[home + 1]; p++)
                                        for (int q = same ? p + 1 : count[other]; q < count[other + 1]; q++)
                                            consider(members[p], members[q]);
                                }
                    }
        }
        start.assign(n + 1, 0);
        for (int i = 0; i < n; i++) {
            std::sort(rows[i].begin(), rows[i].end());
            start[i + 1] = start[i] + (int) rows[i].size();
        }
        neighbours.clear();
        neighbours.reserve(start[n]);
        for (int i = 0; i < n; i++)
            neighbours.insert(neighbours.end(), rows[i].begin(), rows[i].end());
        slicesFor(nt);  // thread slices of about equal pair counts (rows stay whole)
        built = true;
        numBuilds++;
        totalBuilds++;
        lastListSize = start[n];
    }

    void slicesFor(int nt) {
        slices.assign(nt + 1, n);
        slices[0] = 0;
        int i = 0;
        for (int t = 1; t < nt; t++) {
            const long long target = (long long) start[n] * t / nt;
            while (i < n && start[i] < target)
                i++;
            slices[t] = i;
        }
    }

    double computeSlice(std::vector<Vec3>& out, const double L[3], int i0, int i1, double fscale) const {
        const double rc2 = cutoff * cutoff, sig2 = sigma * sigma;
        double e = 0.0;
        for (int i = i0; i < i1; i++) {
            const Vec3 wi = w[i];
            double fx = 0.0, fy = 0.0, fz = 0.0;
            for (int p = start[i]; p < start[i + 1]; p++) {
                const int j = neighbours[p];
                const double dx = minImage(w[j][0] - wi[0], L[0]);
                const double dy = minImage(w[j][1] - wi[1], L[1]);
                const double dz = minImage(w[j][2] - wi[2], L[2]);
                const double r2 = dx * dx + dy * dy + dz * dz;
                if (r2 >= rc2)
                    continue;
                const double ir2 = sig2 / r2, sr6 = ir2 * ir2 * ir2;
                e += sr6 * sr6 - sr6 - shift;
                const double ff = fscale * (2.0 * sr6 * sr6 - sr6) / r2;
                out[j][0] += dx * ff;
                out[j][1] += dy * ff;
                out[j][2] += dz * ff;
                fx -= dx * ff;
                fy -= dy * ff;
                fz -= dz * ff;
            }
            out[i][0] += fx;
            out[i][1] += fy;
            out[i][2] += fz;
        }
        return e;
    }

    int n = 0, numBuilds = 0;  // numBuilds: of this kernel
    bool built = false;
    double sigma = 1.0, cutoff = 2.5, skin = 0.1, shift = 0.0;
    double L0[3] = {0.0, 0.0, 0.0};
    std::string strengthName, epsilonName;
    std::vector<int> exStart, exList, start, neighbours, slices;
    std::vector<Vec3> w, image, frac0;
    std::vector<std::vector<Vec3>> buffers;
    std::vector<double> energies, maxDisp2;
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
//   epsilon sigma cutoff strength skin strengthName epsilonName exclusions="i j i j ..."/>
class GrainPairForceProxy : public SerializationProxy {
public:
    GrainPairForceProxy() : SerializationProxy("RiceommGrainPairForce") {}
    void serialize(const void* object, SerializationNode& node) const override {
        const auto& f = *reinterpret_cast<const GrainPairForce*>(object);
        node.setIntProperty("version", 1);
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
    }
    void* deserialize(const SerializationNode& node) const override {
        if (node.getIntProperty("version") != 1)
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
        } catch (...) {
            delete f;
            throw;
        }
        return f;
    }
};

int registerGrainPairForce() {
    int registered = 0;
    for (int p = 0; p < Platform::getNumPlatforms(); p++) {
        Platform& platform = Platform::getPlatform(p);
        if (platform.getName() == "Reference" || platform.getName() == "CPU") {
            platform.registerKernelFactory(PAIR_KERNEL_NAME, new GrainPairKernelFactory());
            registered++;
        }
    }
    SerializationProxy::registerProxy(typeid(GrainPairForce), new GrainPairForceProxy());
    return registered;
}

}  // namespace riceomm

extern "C" long long riceomm_pair_list_builds() { return riceomm::totalBuilds; }
extern "C" long long riceomm_pair_list_size() { return riceomm::lastListSize; }
