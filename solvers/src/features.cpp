#include "mirrorcal/solvers/features.hpp"

#include <pcl/features/fpfh.h>
#include <pcl/features/fpfh_omp.h>
#include <pcl/point_cloud.h>
#include <pcl/point_types.h>
#include <pcl/search/kdtree.h>

#include <cmath>
#include <flann/flann.hpp>

#include "mirrorcal/geometry/error.hpp"
#include "mirrorcal/geometry/limits.hpp"
#include "mirrorcal/geometry/parallel.hpp"

namespace mirrorcal::solvers {

std::string FpfhOptions::Validate() const {
  if (!(std::isfinite(radius_m) && radius_m > 0.0))
    return "radius_m: must be finite and > 0 (metres)";
  if (threads < 1 || threads > kMaxThreads)
    return "threads: must be in [1, " + std::to_string(kMaxThreads) + "]";
  return "";
}

Features ComputeFpfh(const Points3& points, const Points3& normals, const FpfhOptions& options,
                     std::vector<bool>* valid) {
  ThrowIfInvalid(options.Validate());
  MIRRORCAL_CHECK(points.cols() == normals.cols(),
                  "points and normals differ in size: " << points.cols() << " vs "
                                                        << normals.cols());
  const Eigen::Index n = points.cols();
  Features features = Features::Zero(33, n);
  if (valid) valid->assign(n, false);

  // PCL's histogram binning has undefined behaviour on NaN angles, so only points with a finite
  // position and normal reach it (they form both the input and the search surface).
  std::vector<int> kept;
  auto cloud = pcl::make_shared<pcl::PointCloud<pcl::PointXYZ>>();
  auto cloud_normals = pcl::make_shared<pcl::PointCloud<pcl::Normal>>();
  for (Eigen::Index i = 0; i < n; ++i) {
    if (!points.col(i).allFinite() || !normals.col(i).allFinite()) continue;
    const Eigen::Vector3f p = points.col(i).cast<float>();
    const Eigen::Vector3f q = normals.col(i).normalized().cast<float>();
    if (!q.allFinite()) continue;
    cloud->push_back(pcl::PointXYZ(p.x(), p.y(), p.z()));
    cloud_normals->push_back(pcl::Normal(q.x(), q.y(), q.z()));
    kept.push_back(static_cast<int>(i));
  }
  if (kept.empty()) return features;

  pcl::PointCloud<pcl::FPFHSignature33> out;
  auto tree = pcl::make_shared<pcl::search::KdTree<pcl::PointXYZ>>();
  if (options.threads > 1) {
    pcl::FPFHEstimationOMP<pcl::PointXYZ, pcl::Normal, pcl::FPFHSignature33> est(
        static_cast<unsigned int>(options.threads));
    est.setInputCloud(cloud);
    est.setInputNormals(cloud_normals);
    est.setSearchMethod(tree);
    est.setRadiusSearch(options.radius_m);
    est.compute(out);
  } else {
    pcl::FPFHEstimation<pcl::PointXYZ, pcl::Normal, pcl::FPFHSignature33> est;
    est.setInputCloud(cloud);
    est.setInputNormals(cloud_normals);
    est.setSearchMethod(tree);
    est.setRadiusSearch(options.radius_m);
    est.compute(out);
  }
  MIRRORCAL_CHECK(out.size() == kept.size(), "PCL returned " << out.size() << " histograms for "
                                                             << kept.size() << " points");
  if (options.own_spfh) {
    // The point's own SPFH over the same radius neighbourhood, PCL's computation of it.
    pcl::FPFHEstimation<pcl::PointXYZ, pcl::Normal, pcl::FPFHSignature33> spfh;
    tree->setInputCloud(cloud);
    Eigen::MatrixXf f1 = Eigen::MatrixXf::Zero(1, 11), f2 = f1, f3 = f1;
    pcl::Indices nn;
    std::vector<float> d2;
    for (std::size_t k = 0; k < kept.size(); ++k) {
      if (tree->radiusSearch(static_cast<pcl::index_t>(k), options.radius_m, nn, d2) < 2) continue;
      f1.setZero();
      f2.setZero();
      f3.setZero();
      spfh.computePointSPFHSignature(*cloud, *cloud_normals, static_cast<pcl::index_t>(k), 0, nn,
                                     f1, f2, f3);
      for (int b = 0; b < 11; ++b) {
        out[k].histogram[b] += f1(0, b);
        out[k].histogram[11 + b] += f2(0, b);
        out[k].histogram[22 + b] += f3(0, b);
      }
    }
  }
  for (std::size_t k = 0; k < kept.size(); ++k) {
    const Eigen::Map<const Eigen::Matrix<float, 33, 1>> h(out[k].histogram);
    // A point without neighbours yields 0/0 in PCL's sub-histogram normalisation.
    if (!h.allFinite() || !(h.sum() > 0.0f)) continue;
    features.col(kept[k]) = h;
    if (valid) (*valid)[kept[k]] = true;
  }
  return features;
}

namespace {

// Row-major copy of the non-zero columns, the layout FLANN indexes.
struct FeatureSet {
  std::vector<float> data;
  std::vector<int> original;
};

FeatureSet NonZeroColumns(const Features& f) {
  FeatureSet s;
  for (Eigen::Index i = 0; i < f.cols(); ++i) {
    if (!f.col(i).allFinite() || f.col(i).cwiseAbs().maxCoeff() == 0.0f) continue;
    s.data.insert(s.data.end(), f.col(i).data(), f.col(i).data() + 33);
    s.original.push_back(static_cast<int>(i));
  }
  return s;
}

// For each row of `queries`, the index (into `base.original`) of its exact nearest neighbour.
// Each query is searched on its own (an exact search of a const index), so `threads` chunks of
// the queries give the same answers as one.
std::vector<int> NearestIn(FeatureSet& base, FeatureSet& queries, int threads) {
  const std::size_t nq = queries.original.size();
  std::vector<int> result(nq, -1);
  if (base.original.empty() || nq == 0) return result;
  flann::Matrix<float> bm(base.data.data(), base.original.size(), 33);
  flann::Index<flann::L2<float>> index(bm, flann::KDTreeSingleIndexParams(15));
  index.buildIndex();
  std::vector<float> dist(nq);
  flann::SearchParams params(flann::FLANN_CHECKS_UNLIMITED, 0.0f, true);
  params.cores = 1;
  ParallelFor(static_cast<Eigen::Index>(nq), threads, [&](Eigen::Index begin, Eigen::Index end) {
    const std::size_t b = static_cast<std::size_t>(begin), n = static_cast<std::size_t>(end - begin);
    if (n == 0) return;
    flann::Matrix<float> qm(queries.data.data() + 33 * b, n, 33);
    flann::Matrix<int> im(result.data() + b, n, 1);
    flann::Matrix<float> dm(dist.data() + b, n, 1);
    index.knnSearch(qm, im, dm, 1, params);
  });
  return result;
}

}  // namespace

std::vector<std::pair<int, int>> MatchFeatures(const Features& source, const Features& target,
                                               bool mutual_filter, int threads) {
  FeatureSet s = NonZeroColumns(source);
  FeatureSet t = NonZeroColumns(target);
  std::vector<std::pair<int, int>> matches;
  if (s.original.empty() || t.original.empty()) return matches;
  std::vector<int> st, ts;
  if (mutual_filter && threads > 1) {
    // The two directions side by side: each builds its own index, which one thread does.
    ParallelTasks(2, threads, [&](int task) {
      if (task == 0) st = NearestIn(t, s, 1);
      else ts = NearestIn(s, t, 1);
    });
  } else {
    st = NearestIn(t, s, threads);
    if (mutual_filter) ts = NearestIn(s, t, threads);
  }
  matches.reserve(st.size());
  for (std::size_t i = 0; i < st.size(); ++i) {
    const int j = st[i];
    if (j < 0) continue;
    if (mutual_filter && ts[j] != static_cast<int>(i)) continue;
    matches.emplace_back(s.original[i], t.original[j]);
  }
  return matches;
}

}  // namespace mirrorcal::solvers
