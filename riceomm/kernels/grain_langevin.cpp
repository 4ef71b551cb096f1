// riceomm GrainLangevinIntegrator: OpenMM's LangevinMiddleIntegrator step, threaded, with a
// counter-based random stream.
//
// The update is exactly that of OpenMM's Reference LangevinMiddleIntegrator for a System without
// constraints or virtual sites (same operations in the same order):
//   v += f/m dt;  x += v dt/2;  v = a v + sqrt(1 - a^2) sqrt(kT/m) R;  x += v dt/2,   a = exp(-gamma dt),
// so at T = 0 both give the same trajectory to the last bit. The Gaussian numbers R come from a
// counter-based generator (SplitMix64 of seed, step and particle; the ziggurat method), so the
// result does not depend on the number of threads or how particles are split over them, and a
// checkpoint (seed and step counter) continues the same stream. Why: OpenMM's Langevin step draws its
// random numbers on one thread and costs about 0.28 ms per step at 3375 beads, a fifth of a riceomm
// step; this one is split over the platform's ThreadPool.
//
// Serves the Reference and CPU platforms (positions, velocities and forces in
// ReferencePlatform::PlatformData). Created from Python through XmlSerializer.

#include "openmm/Integrator.h"
#include "openmm/OpenMMException.h"
#include "openmm/Platform.h"
#include "openmm/System.h"
#include "openmm/internal/ContextImpl.h"
#include "openmm/internal/ThreadPool.h"
#include "openmm/reference/ReferencePlatform.h"
#include "openmm/serialization/SerializationNode.h"
#include "openmm/serialization/SerializationProxy.h"
#include "threads.h"

#include <cmath>
#include <cstdint>
#include <istream>
#include <ostream>
#include <string>
#include <typeinfo>
#include <vector>

using namespace OpenMM;

namespace riceomm {

// OpenMM's BOLTZ [kJ/(mol K)] (SimTKOpenMMRealType.h): kB * NA / 1000.
static const double BOLTZ_KJ = 1.380649e-23 * 6.02214076e23 / 1000.0;

static inline uint64_t splitmix(uint64_t z) {
    z += 0x9E3779B97F4A7C15ULL;
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
    return z ^ (z >> 31);
}

// Ziggurat tables for the standard normal density f(x) = exp(-x^2/2): 128 layers of equal area V,
// the base layer holding the tail beyond R (Marsaglia & Tsang 2000, in Doornik's 2005 form, which
// draws the layer and the abscissa from independent bits).
struct Ziggurat {
    static constexpr int C = 128;
    static constexpr double R = 3.442619855899, V = 9.91256303526217e-3;
    double x[C + 1], ratio[C];
    Ziggurat() {
        double f = std::exp(-0.5 * R * R);
        x[0] = V / f;  // the base layer: a rectangle of area V containing the tail
        x[1] = R;
        x[C] = 0.0;
        for (int i = 2; i < C; i++) {
            x[i] = std::sqrt(-2.0 * std::log(V / x[i - 1] + f));
            f = std::exp(-0.5 * x[i] * x[i]);
        }
        for (int i = 0; i < C; i++)
            ratio[i] = x[i + 1] / x[i];
    }
};
static const Ziggurat& ziggurat() {
    static const Ziggurat z;
    return z;
}

// The Gaussian numbers of one particle at one step: a SplitMix64 stream keyed by (seed, step,
// particle); each number by the ziggurat (one 64-bit draw: 7 low bits pick the layer, the top 53
// the abscissa; about 1 % of draws need the wedge or tail test).
class ParticleNormals {
public:
    ParticleNormals(uint64_t seed, uint64_t step, uint64_t particle)
        : state(splitmix(splitmix(seed ^ splitmix(step)) + particle)), z(ziggurat()) {}
    double next() {
        while (true) {
            const uint64_t r = draw();
            const int i = (int) (r & 0x7F);
            const double u = ((r >> 11) * 0x1.0p-53) * 2.0 - 1.0;  // [-1, 1)
            if (std::fabs(u) < z.ratio[i])
                return u * z.x[i];
            if (i == 0)
                return tail(u < 0.0);
            const double xx = u * z.x[i];
            const double f0 = std::exp(-0.5 * (z.x[i] * z.x[i] - xx * xx));
            const double f1 = std::exp(-0.5 * (z.x[i + 1] * z.x[i + 1] - xx * xx));
            if (f1 + uniformOpen() * (f0 - f1) < 1.0)
                return xx;
        }
    }
private:
    uint64_t draw() {
        state += 0x9E3779B97F4A7C15ULL;
        return splitmix(state);
    }
    double uniformOpen() {  // (0, 1)
        return ((draw() >> 11) + 0.5) * 0x1.0p-53;
    }
    double tail(bool negative) {  // beyond R (Marsaglia 1964)
        double a, b;
        do {
            a = std::log(uniformOpen()) / Ziggurat::R;
            b = std::log(uniformOpen());
        } while (-2.0 * b < a * a);
        return negative ? a - Ziggurat::R : Ziggurat::R - a;
    }
    uint64_t state;
    const Ziggurat& z;
};

class GrainLangevinIntegrator : public Integrator {
public:
    double temperature = 300.0, friction = 1.0;  // K, 1/ps (OpenMM units, as LangevinMiddleIntegrator)
    long long seed = 1;
    unsigned long long stepCounter = 0;  // steps taken: the random stream's counter (checkpointed)

    void step(int steps) override {
        if (context == nullptr)
            throw OpenMMException("GrainLangevinIntegrator is not bound to a Context");
        for (int s = 0; s < steps; s++) {
            context->updateContextState();
            context->calcForcesAndEnergy(true, false, getIntegrationForceGroups());
            update();
        }
    }

protected:
    void initialize(ContextImpl& ctx) override {
        if (owner != nullptr && &ctx.getOwner() != owner)
            throw OpenMMException("GrainLangevinIntegrator is already bound to another Context");
        context = &ctx;
        owner = &ctx.getOwner();
        const std::string name = ctx.getPlatform().getName();
        if (name != "Reference" && name != "CPU")
            throw OpenMMException("GrainLangevinIntegrator runs on the Reference and CPU platforms, not " + name);
        const System& system = ctx.getSystem();
        if (system.getNumConstraints() > 0)
            throw OpenMMException("GrainLangevinIntegrator: the System has " + std::to_string(system.getNumConstraints()) +
                                  " constraints; use OpenMM's LangevinMiddleIntegrator for constrained Systems");
        invMass.resize(system.getNumParticles());
        mass.resize(system.getNumParticles());
        for (int i = 0; i < system.getNumParticles(); i++) {
            if (system.isVirtualSite(i))
                throw OpenMMException("GrainLangevinIntegrator: virtual sites are not supported");
            mass[i] = system.getParticleMass(i);
            invMass[i] = mass[i] == 0.0 ? 0.0 : 1.0 / mass[i];
        }
    }
    std::vector<std::string> getKernelNames() override { return {}; }
    bool kineticEnergyRequiresForce() const override { return false; }
    // velocities live half a step behind the positions (leapfrog), as LangevinMiddleIntegrator's
    double getVelocityTimeOffset() const override { return 0.5 * getStepSize(); }
    double computeKineticEnergy() override {
        auto* data = reinterpret_cast<ReferencePlatform::PlatformData*>(context->getPlatformData());
        const std::vector<Vec3>& v = *data->velocities;
        double e = 0.0;
        for (size_t i = 0; i < v.size(); i++)
            e += mass[i] * v[i].dot(v[i]);
        return 0.5 * e;
    }
    // The random stream's whole state (key and counter), as OpenMM's integrators checkpoint theirs:
    // a Context built with another seed continues the checkpointed stream.
    void createCheckpoint(std::ostream& stream) const override {
        stream.write(reinterpret_cast<const char*>(&seed), sizeof(seed));
        stream.write(reinterpret_cast<const char*>(&stepCounter), sizeof(stepCounter));
    }
    void loadCheckpoint(std::istream& stream) override {
        stream.read(reinterpret_cast<char*>(&seed), sizeof(seed));
        stream.read(reinterpret_cast<char*>(&stepCounter), sizeof(stepCounter));
    }

private:
    void update() {
        auto* data = reinterpret_cast<ReferencePlatform::PlatformData*>(context->getPlatformData());
        std::vector<Vec3>& x = *data->positions;
        std::vector<Vec3>& v = *data->velocities;
        const std::vector<Vec3>& f = *data->forces;
        const double dt = getStepSize(), half = 0.5 * dt;
        const double a = std::exp(-dt * friction), noise = std::sqrt(1.0 - a * a), kT = BOLTZ_KJ * temperature;
        const uint64_t key = (uint64_t) seed, step = stepCounter;
        const int n = (int) x.size();
        ThreadPool& pool = data->threads;
        const int nt = threadCount(pool);
        parallelFor(pool, nt, [&](ThreadPool&, int t) {
            const auto [lo, hi] = threadRange(n, t, nt);
            for (int i = lo; i < hi; i++) {
                if (invMass[i] == 0.0)
                    continue;
                ParticleNormals normal(key, step, (uint64_t) i);
                const double g0 = normal.next(), g1 = normal.next(), g2 = normal.next();
                v[i] += f[i] * (invMass[i] * dt);
                Vec3 xp = x[i] + v[i] * half;
                v[i] = v[i] * a + Vec3(g0, g1, g2) * (noise * std::sqrt(kT * invMass[i]));
                x[i] = xp + v[i] * half;
            }
        });
        data->time += dt;
        data->stepCount++;
        stepCounter++;
    }
    std::vector<double> invMass, mass;
};

// <Integrator type="RiceommGrainLangevinIntegrator" version="1" stepSize constraintTolerance
//   integrationForceGroups temperature friction seed stepCounter/>
class GrainLangevinIntegratorProxy : public SerializationProxy {
public:
    GrainLangevinIntegratorProxy() : SerializationProxy("RiceommGrainLangevinIntegrator") {}
    void serialize(const void* object, SerializationNode& node) const override {
        const auto& g = *reinterpret_cast<const GrainLangevinIntegrator*>(object);
        node.setIntProperty("version", 1);
        node.setDoubleProperty("stepSize", g.getStepSize());
        node.setDoubleProperty("constraintTolerance", g.getConstraintTolerance());
        node.setIntProperty("integrationForceGroups", g.getIntegrationForceGroups());
        node.setDoubleProperty("temperature", g.temperature);
        node.setDoubleProperty("friction", g.friction);
        node.setLongProperty("seed", g.seed);
        node.setLongProperty("stepCounter", (long long) g.stepCounter);
    }
    void* deserialize(const SerializationNode& node) const override {
        if (node.getIntProperty("version") != 1)
            throw OpenMMException("RiceommGrainLangevinIntegrator: unsupported version");
        auto* g = new GrainLangevinIntegrator();
        try {
            g->setStepSize(node.getDoubleProperty("stepSize"));
            g->setConstraintTolerance(node.getDoubleProperty("constraintTolerance", 1e-5));
            g->setIntegrationForceGroups(node.getIntProperty("integrationForceGroups", 0xFFFFFFFF));
            g->temperature = node.getDoubleProperty("temperature");
            g->friction = node.getDoubleProperty("friction");
            g->seed = node.getLongProperty("seed", 1);
            g->stepCounter = (unsigned long long) node.getLongProperty("stepCounter", 0);
            if (!(g->getStepSize() > 0.0) || !(g->temperature >= 0.0) || !(g->friction >= 0.0))
                throw OpenMMException("RiceommGrainLangevinIntegrator: stepSize must be > 0, temperature and friction >= 0");
        } catch (...) {
            delete g;
            throw;
        }
        return g;
    }
};

void registerGrainLangevinIntegrator() {
    SerializationProxy::registerProxy(typeid(GrainLangevinIntegrator), new GrainLangevinIntegratorProxy());
}

}  // namespace riceomm
