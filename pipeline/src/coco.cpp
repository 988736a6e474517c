// COCO-style instance-mask evaluation (pycocotools' COCOeval, iouType "segm") and COCO JSON
// files. The comments cite the pycocotools code each step reproduces (cocoeval.py, mask.py,
// maskApi.c of cocodataset/cocoapi).
#include "mirrorcal/pipeline/coco.hpp"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <limits>
#include <map>
#include <numeric>
#include <sstream>

#include <nlohmann/json.hpp>

#include "mirrorcal/datasets/file_io.hpp"
#include "mirrorcal/geometry/error.hpp"

namespace mirrorcal::pipeline {
namespace {

using Json = nlohmann::json;
using OrderedJson = nlohmann::ordered_json;

constexpr const char* kCoco = "<coco>";

std::string Indexed(const std::string& name, std::size_t i) {
  return name + "[" + std::to_string(i) + "]";
}

// numpy.linspace(start, stop, num): start + k * ((stop - start) / (num - 1)), the last element
// exactly stop (numpy/core/function_base.py). pycocotools builds its IoU and recall thresholds
// this way; the same arithmetic gives the same doubles, so ties at a threshold behave alike.
std::vector<double> Linspace(double start, double stop, int num) {
  std::vector<double> v(num);
  const double step = (stop - start) / static_cast<double>(num - 1);
  for (int k = 0; k < num; ++k) v[k] = static_cast<double>(k) * step + start;
  v[num - 1] = stop;
  return v;
}

// The image index of each id, checked unique.
std::map<int, std::size_t> ImageIndex(const std::vector<CocoImage>& images, const std::string& source) {
  std::map<int, std::size_t> index;
  for (std::size_t i = 0; i < images.size(); ++i) {
    const CocoImage& im = images[i];
    if (im.id < 0) throw InputError(source, Indexed("images", i) + ".id", "must be >= 0");
    if (im.width_px <= 0 || im.height_px <= 0)
      throw InputError(source, Indexed("images", i) + (im.width_px <= 0 ? ".width" : ".height"),
                       "must be > 0");
    if (!index.emplace(im.id, i).second)
      throw InputError(source, Indexed("images", i) + ".id",
                       "duplicate image id " + std::to_string(im.id));
  }
  return index;
}

std::size_t PixelCount(const CocoImage& im) {
  return static_cast<std::size_t>(im.width_px) * static_cast<std::size_t>(im.height_px);
}

void CheckMask(const std::vector<std::uint8_t>& mask, const CocoImage& im, const std::string& source,
               const std::string& field) {
  if (mask.size() != PixelCount(im))
    throw InputError(source, field,
                     "has " + std::to_string(mask.size()) + " pixels, image " +
                         std::to_string(im.id) + " is " + std::to_string(im.width_px) + " x " +
                         std::to_string(im.height_px));
}

void CheckGroundTruth(const CocoGroundTruth& gt, const std::map<int, std::size_t>& images,
                      const std::string& source) {
  std::map<int, int> categories;
  for (std::size_t i = 0; i < gt.categories.size(); ++i)
    if (!categories.emplace(gt.categories[i].id, 0).second)
      throw InputError(source, Indexed("categories", i) + ".id",
                       "duplicate category id " + std::to_string(gt.categories[i].id));
  for (std::size_t i = 0; i < gt.annotations.size(); ++i) {
    const CocoAnnotation& a = gt.annotations[i];
    const auto it = images.find(a.image_id);
    if (it == images.end())
      throw InputError(source, Indexed("annotations", i) + ".image_id",
                       "unknown image id " + std::to_string(a.image_id));
    CheckMask(a.mask, gt.images[it->second], source, Indexed("annotations", i) + ".mask");
  }
}

void CheckDetections(const std::vector<CocoDetection>& dets, const std::vector<CocoImage>& images,
                     const std::map<int, std::size_t>& index, const std::string& source) {
  for (std::size_t i = 0; i < dets.size(); ++i) {
    const CocoDetection& d = dets[i];
    const auto it = index.find(d.image_id);
    // pycocotools' loadRes asserts "Results do not correspond to current coco set".
    if (it == index.end())
      throw InputError(source, Indexed("detections", i) + ".image_id",
                       "unknown image id " + std::to_string(d.image_id));
    CheckMask(d.mask, images[it->second], source, Indexed("detections", i) + ".mask");
    if (!std::isfinite(d.score))
      throw InputError(source, Indexed("detections", i) + ".score", "must be finite");
  }
}

std::size_t Area(const std::vector<std::uint8_t>& m) {
  return static_cast<std::size_t>(std::count_if(m.begin(), m.end(), [](std::uint8_t v) { return v != 0; }));
}

// What evaluateImg returns for one (image, category) at area range "all": the kept detections
// (sorted, truncated) with their matches per threshold, and the ground truths' ignore flags.
struct ImageEval {
  std::vector<double> scores;                ///< per kept detection, in sorted order
  std::vector<std::vector<char>> matched;    ///< [threshold][detection]
  std::vector<std::vector<char>> ignored;    ///< [threshold][detection]
  int non_ignored_gt = 0;
};

ImageEval EvaluateImage(const std::vector<const CocoAnnotation*>& gts_in,
                        const std::vector<const CocoDetection*>& dts_in,
                        const CocoEvalOptions& o) {
  // gtind = argsort(_ignore, kind='mergesort'): non-crowd first, stable.
  std::vector<const CocoAnnotation*> gts = gts_in;
  std::stable_sort(gts.begin(), gts.end(), [](const CocoAnnotation* a, const CocoAnnotation* b) {
    return static_cast<int>(a->iscrowd) < static_cast<int>(b->iscrowd);
  });
  // dtind = argsort(-score, kind='mergesort')[:maxDet]: score descending, stable.
  std::vector<const CocoDetection*> dts = dts_in;
  std::stable_sort(dts.begin(), dts.end(), [](const CocoDetection* a, const CocoDetection* b) {
    return -a->score < -b->score;
  });
  if (dts.size() > static_cast<std::size_t>(o.max_detections)) dts.resize(o.max_detections);

  const std::size_t G = gts.size(), D = dts.size(), T = o.iou_thresholds.size();
  std::vector<double> iou(D * G);
  for (std::size_t d = 0; d < D; ++d)
    for (std::size_t g = 0; g < G; ++g)
      iou[d * G + g] = MaskIou(dts[d]->mask, gts[g]->mask, gts[g]->iscrowd);

  ImageEval e;
  e.scores.resize(D);
  for (std::size_t d = 0; d < D; ++d) e.scores[d] = dts[d]->score;
  for (const CocoAnnotation* g : gts) e.non_ignored_gt += g->iscrowd ? 0 : 1;
  e.matched.assign(T, std::vector<char>(D, 0));
  e.ignored.assign(T, std::vector<char>(D, 0));
  for (std::size_t t = 0; t < T; ++t) {
    std::vector<char> gt_taken(G, 0);
    for (std::size_t d = 0; d < D; ++d) {
      // cocoeval.py evaluateImg: the best unmatched ground truth with IoU >= t; ">=" because a
      // candidate is skipped only when its IoU is below the best so far, which also hands an
      // IoU tie to the later ground truth. Crowd ground truth may be matched again; once a
      // regular one is matched the (sorted-last) crowd ones are not looked at.
      double best = std::min(o.iou_thresholds[t], 1.0 - 1e-10);
      int m = -1;
      for (std::size_t g = 0; g < G; ++g) {
        if (gt_taken[g] && !gts[g]->iscrowd) continue;
        if (m > -1 && !gts[m]->iscrowd && gts[g]->iscrowd) break;
        if (iou[d * G + g] < best) continue;
        best = iou[d * G + g];
        m = static_cast<int>(g);
      }
      if (m == -1) continue;  // a false positive (area range "all": never ignored)
      e.ignored[t][d] = gts[m]->iscrowd ? 1 : 0;
      e.matched[t][d] = 1;
      gt_taken[m] = 1;
    }
  }
  return e;
}

}  // namespace

std::vector<double> CocoIouThresholds() {
  // np.linspace(.5, 0.95, int(np.round((0.95 - .5) / .05)) + 1, endpoint=True)
  return Linspace(0.5, 0.95, 10);
}

std::string CocoEvalOptions::Validate() const {
  if (iou_thresholds.empty()) return "iou_thresholds: must not be empty";
  for (double t : iou_thresholds)
    if (!std::isfinite(t) || t <= 0.0 || t > 1.0) return "iou_thresholds: each must be in (0, 1]";
  if (max_detections <= 0) return "max_detections: must be > 0";
  return "";
}

double CocoEvalSummary::MapAt(double t) const {
  for (std::size_t k = 0; k < iou_thresholds.size(); ++k)
    if (std::abs(iou_thresholds[k] - t) < 1e-9) return map[k];
  MIRRORCAL_CHECK(false, "IoU threshold " << t << " was not evaluated");
  return -1.0;
}

double CocoEvalSummary::MeanMap() const {
  // summarize(): mean of precision[s > -1] over thresholds, recall points and categories; each
  // threshold has the same valid categories, so it is the mean of the per-threshold mAPs.
  if (map.empty() || map[0] < 0.0) return -1.0;
  return std::accumulate(map.begin(), map.end(), 0.0) / static_cast<double>(map.size());
}

double MaskIou(const std::vector<std::uint8_t>& a, const std::vector<std::uint8_t>& b,
               bool b_is_crowd) {
  MIRRORCAL_CHECK(a.size() == b.size(), "mask sizes differ: " << a.size() << " vs " << b.size());
  std::size_t inter = 0, area_a = 0, area_b = 0;
  for (std::size_t i = 0; i < a.size(); ++i) {
    const bool x = a[i] != 0, y = b[i] != 0;
    area_a += x;
    area_b += y;
    inter += x && y;
  }
  // maskApi.c rleIou: u = crowd ? |a| : |a| + |b| - i; pairs whose boxes do not overlap (an
  // empty mask included) are 0 without dividing.
  const std::size_t u = b_is_crowd ? area_a : area_a + area_b - inter;
  if (inter == 0 || u == 0) return 0.0;
  return static_cast<double>(inter) / static_cast<double>(u);
}

CocoEvalSummary EvaluateCoco(const CocoGroundTruth& gt, const std::vector<CocoDetection>& detections,
                             const CocoEvalOptions& o) {
  ThrowIfInvalid(o.Validate());
  const std::map<int, std::size_t> images = ImageIndex(gt.images, kCoco);
  CheckGroundTruth(gt, images, kCoco);
  CheckDetections(detections, gt.images, images, kCoco);

  const std::size_t T = o.iou_thresholds.size();
  // p.recThrs = np.linspace(.0, 1.00, int(np.round((1.00 - .0) / .01)) + 1, endpoint=True)
  const std::vector<double> recall_points = Linspace(0.0, 1.0, 101);
  const double eps = std::numeric_limits<double>::epsilon();  // np.spacing(1)

  CocoEvalSummary s;
  s.iou_thresholds = o.iou_thresholds;
  s.images = static_cast<int>(gt.images.size());
  s.map.assign(T, -1.0);
  std::vector<double> ap_sum(T, 0.0);
  int categories_with_gt = 0;

  for (const CocoCategory& cat : gt.categories) {
    // p.imgIds are sorted; each (image, category) keeps the input order of its annotations and
    // detections (_prepare appends in file order).
    std::map<int, std::vector<const CocoAnnotation*>> gts;
    std::map<int, std::vector<const CocoDetection*>> dts;
    for (const CocoAnnotation& a : gt.annotations)
      if (a.category_id == cat.id) gts[a.image_id].push_back(&a);
    for (const CocoDetection& d : detections)
      if (d.category_id == cat.id) dts[d.image_id].push_back(&d);

    CocoCategoryResult c;
    c.category_id = cat.id;
    // accumulate(): the images' kept detections concatenated in image order.
    std::vector<double> scores;
    std::vector<std::vector<char>> matched(T), ignored(T);
    int npig = 0;
    for (const auto& [image_id, index] : images) {
      (void)index;
      const auto g = gts.find(image_id);
      const auto d = dts.find(image_id);
      if (g == gts.end() && d == dts.end()) continue;  // evaluateImg returns None
      const ImageEval e = EvaluateImage(g == gts.end() ? std::vector<const CocoAnnotation*>{} : g->second,
                                        d == dts.end() ? std::vector<const CocoDetection*>{} : d->second, o);
      scores.insert(scores.end(), e.scores.begin(), e.scores.end());
      for (std::size_t t = 0; t < T; ++t) {
        matched[t].insert(matched[t].end(), e.matched[t].begin(), e.matched[t].end());
        ignored[t].insert(ignored[t].end(), e.ignored[t].begin(), e.ignored[t].end());
      }
      npig += e.non_ignored_gt;
    }
    c.ground_truths = npig;
    c.detections = static_cast<int>(scores.size());
    c.ap.assign(T, -1.0);
    c.recall.assign(T, -1.0);
    c.true_positives.assign(T, 0);
    s.ground_truths += npig;
    s.detections += c.detections;
    if (npig == 0) {  // "if npig == 0: continue": precision stays -1
      s.categories.push_back(c);
      continue;
    }
    ++categories_with_gt;
    // inds = np.argsort(-dtScores, kind='mergesort')
    std::vector<std::size_t> order(scores.size());
    std::iota(order.begin(), order.end(), 0);
    std::stable_sort(order.begin(), order.end(),
                     [&](std::size_t a, std::size_t b) { return -scores[a] < -scores[b]; });
    const std::size_t nd = order.size();
    for (std::size_t t = 0; t < T; ++t) {
      // tps = dtm & ~dtIg, fps = ~dtm & ~dtIg; cumulative sums; rc = tp / npig,
      // pr = tp / (fp + tp + eps). Ignored detections stay in the arrays (no increment).
      std::vector<double> rc(nd), pr(nd);
      double tp = 0.0, fp = 0.0;
      for (std::size_t i = 0; i < nd; ++i) {
        const std::size_t k = order[i];
        if (!ignored[t][k]) {
          if (matched[t][k]) tp += 1.0; else fp += 1.0;
        }
        rc[i] = tp / static_cast<double>(npig);
        pr[i] = tp / (fp + tp + eps);
      }
      c.true_positives[t] = static_cast<int>(tp);
      c.recall[t] = nd ? rc[nd - 1] : 0.0;
      // Precision envelope: pr[i-1] = max(pr[i-1], pr[i]) from the right.
      for (std::size_t i = nd; i-- > 1;)
        if (pr[i] > pr[i - 1]) pr[i - 1] = pr[i];
      // q[ri] = pr[searchsorted(rc, recThrs, side='left')[ri]]; an index past the end raises
      // IndexError in pycocotools, which leaves that and every later sample at 0.
      double sum = 0.0;
      for (double r : recall_points) {
        const std::size_t j =
            static_cast<std::size_t>(std::lower_bound(rc.begin(), rc.end(), r) - rc.begin());
        if (j >= nd) break;
        sum += pr[j];
      }
      c.ap[t] = sum / static_cast<double>(recall_points.size());
      ap_sum[t] += c.ap[t];
    }
    s.categories.push_back(c);
  }
  if (categories_with_gt > 0)
    for (std::size_t t = 0; t < T; ++t) s.map[t] = ap_sum[t] / categories_with_gt;
  return s;
}

// ---------------------------------------------------------------------------------------------
// RLE

std::vector<std::uint32_t> EncodeRle(const std::vector<std::uint8_t>& mask, int w, int h) {
  MIRRORCAL_CHECK(w > 0 && h > 0 && mask.size() == static_cast<std::size_t>(w) * h,
                  "mask of " << mask.size() << " pixels is not " << w << " x " << h);
  // maskApi.c rleEncode over the Fortran-order pixels: runs alternate starting with 0.
  std::vector<std::uint32_t> counts;
  bool value = false;
  std::uint32_t run = 0;
  for (int x = 0; x < w; ++x) {
    for (int y = 0; y < h; ++y) {
      const bool v = mask[static_cast<std::size_t>(y) * w + x] != 0;
      if (v != value) {
        counts.push_back(run);
        run = 0;
        value = v;
      }
      ++run;
    }
  }
  counts.push_back(run);
  return counts;
}

std::vector<std::uint8_t> DecodeRle(const std::vector<std::uint32_t>& counts, int w, int h,
                                    const std::string& source, const std::string& field) {
  const std::size_t n = static_cast<std::size_t>(w) * static_cast<std::size_t>(h);
  std::uint64_t total = 0;
  for (std::uint32_t c : counts) total += c;
  if (total != n)
    throw InputError(source, field,
                     "run lengths sum to " + std::to_string(total) + ", size " + std::to_string(h) +
                         " x " + std::to_string(w) + " needs " + std::to_string(n));
  std::vector<std::uint8_t> mask(n, 0);
  std::size_t i = 0;  // Fortran-order pixel index: x * h + y
  for (std::size_t k = 0; k < counts.size(); ++k) {
    if (k % 2 == 1)
      for (std::size_t j = i; j < i + counts[k]; ++j) {
        const std::size_t x = j / static_cast<std::size_t>(h), y = j % static_cast<std::size_t>(h);
        mask[y * static_cast<std::size_t>(w) + x] = 255;
      }
    i += counts[k];
  }
  return mask;
}

std::string CompressRle(const std::vector<std::uint32_t>& counts) {
  // maskApi.c rleToString.
  std::string s;
  for (std::size_t i = 0; i < counts.size(); ++i) {
    long long x = counts[i];
    if (i > 2) x -= static_cast<long long>(counts[i - 2]);
    bool more = true;
    while (more) {
      char c = static_cast<char>(x & 0x1f);
      x >>= 5;  // arithmetic shift: negative differences keep their sign
      more = (c & 0x10) ? x != -1 : x != 0;
      if (more) c |= 0x20;
      s.push_back(static_cast<char>(c + 48));
    }
  }
  return s;
}

std::vector<std::uint32_t> DecompressRle(const std::string& s, const std::string& source,
                                         const std::string& field) {
  // maskApi.c rleFrString.
  std::vector<std::uint32_t> counts;
  std::size_t p = 0;
  while (p < s.size()) {
    long long x = 0;
    int k = 0;
    bool more = true;
    while (more) {
      if (p >= s.size())
        throw InputError(source, field, "truncated compressed RLE at character " + std::to_string(p));
      const int ch = static_cast<unsigned char>(s[p]);
      if (ch < 48 || ch > 111)
        throw InputError(source, field,
                         "character " + std::to_string(p) + " is outside the RLE alphabet (48..111)");
      if (k >= 12) throw InputError(source, field, "a count longer than 60 bits");
      const long long c = ch - 48;
      x |= (c & 0x1f) << (5 * k);
      more = (c & 0x20) != 0;
      ++p;
      ++k;
      if (!more && (c & 0x10)) x |= -(1LL << (5 * k));  // sign-extend: x |= -1 << 5k
    }
    if (counts.size() > 2) x += counts[counts.size() - 2];
    if (x < 0 || x > std::numeric_limits<std::uint32_t>::max())
      throw InputError(source, field,
                       "count " + std::to_string(counts.size()) + " decodes to " + std::to_string(x));
    counts.push_back(static_cast<std::uint32_t>(x));
  }
  return counts;
}

std::vector<double> MaskBbox(const std::vector<std::uint8_t>& mask, int w, int h) {
  MIRRORCAL_CHECK(w > 0 && h > 0 && mask.size() == static_cast<std::size_t>(w) * h,
                  "mask of " << mask.size() << " pixels is not " << w << " x " << h);
  int x0 = w, y0 = h, x1 = -1, y1 = -1;
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x)
      if (mask[static_cast<std::size_t>(y) * w + x]) {
        x0 = std::min(x0, x);
        x1 = std::max(x1, x);
        y0 = std::min(y0, y);
        y1 = std::max(y1, y);
      }
  if (x1 < 0) return {0.0, 0.0, 0.0, 0.0};
  return {double(x0), double(y0), double(x1 - x0 + 1), double(y1 - y0 + 1)};
}

// ---------------------------------------------------------------------------------------------
// JSON files

namespace {

// Reading: every access names the file and the JSON path of the field.
class Reader {
 public:
  explicit Reader(std::string path) : path_(std::move(path)) {}

  Json Parse() const {
    std::ifstream f(path_, std::ios::binary);
    if (!f) throw InputError(path_, "<file>", "cannot read");
    std::ostringstream os;
    os << f.rdbuf();
    try {
      return Json::parse(os.str());
    } catch (const Json::parse_error& e) {
      throw InputError(path_, "<json>", std::string("not valid JSON: ") + e.what());
    }
  }
  const Json& Member(const Json& obj, const std::string& key, const std::string& field) const {
    if (!obj.is_object()) throw InputError(path_, field, "must be an object");
    const auto it = obj.find(key);
    if (it == obj.end()) throw InputError(path_, Join(field, key), "missing");
    return *it;
  }
  const Json& Array(const Json& obj, const std::string& key, const std::string& field) const {
    const Json& v = Member(obj, key, field);
    if (!v.is_array()) throw InputError(path_, Join(field, key), "must be an array");
    return v;
  }
  int Int(const Json& v, const std::string& field) const {
    if (!v.is_number_integer()) throw InputError(path_, field, "must be an integer");
    if (v.is_number_unsigned() ? v.get<std::uint64_t>() > std::numeric_limits<int>::max()
                               : (v.get<std::int64_t>() < std::numeric_limits<int>::min() ||
                                  v.get<std::int64_t>() > std::numeric_limits<int>::max()))
      throw InputError(path_, field, "out of the range of int");
    return static_cast<int>(v.get<std::int64_t>());
  }
  int IntMember(const Json& obj, const std::string& key, const std::string& field) const {
    return Int(Member(obj, key, field), Join(field, key));
  }
  double Number(const Json& v, const std::string& field) const {
    if (!v.is_number()) throw InputError(path_, field, "must be a number");
    const double x = v.get<double>();
    if (!std::isfinite(x)) throw InputError(path_, field, "must be finite");
    return x;
  }
  std::string String(const Json& v, const std::string& field) const {
    if (!v.is_string()) throw InputError(path_, field, "must be a string");
    return v.get<std::string>();
  }
  bool Flag(const Json& v, const std::string& field) const {
    if (v.is_boolean()) return v.get<bool>();
    const int i = Int(v, field);
    if (i != 0 && i != 1) throw InputError(path_, field, "must be 0 or 1");
    return i == 1;
  }
  // A segmentation in RLE form, checked against the image's size.
  std::vector<std::uint8_t> Segmentation(const Json& seg, const CocoImage& im,
                                         const std::string& field) const {
    if (seg.is_array())
      throw InputError(path_, field, "polygon segmentations are not supported (use RLE)");
    const Json& size = Member(seg, "size", field);
    if (!size.is_array() || size.size() != 2)
      throw InputError(path_, field + ".size", "must be [height, width]");
    const int h = Int(size[0], field + ".size[0]"), w = Int(size[1], field + ".size[1]");
    if (h != im.height_px || w != im.width_px)
      throw InputError(path_, field + ".size",
                       "[" + std::to_string(h) + ", " + std::to_string(w) + "] is not image " +
                           std::to_string(im.id) + "'s [" + std::to_string(im.height_px) + ", " +
                           std::to_string(im.width_px) + "]");
    const Json& counts = Member(seg, "counts", field);
    std::vector<std::uint32_t> c;
    if (counts.is_string()) {
      c = DecompressRle(counts.get<std::string>(), path_, field + ".counts");
    } else if (counts.is_array()) {
      for (std::size_t i = 0; i < counts.size(); ++i) {
        const int v = Int(counts[i], Indexed(field + ".counts", i));
        if (v < 0) throw InputError(path_, Indexed(field + ".counts", i), "must be >= 0");
        c.push_back(static_cast<std::uint32_t>(v));
      }
    } else {
      throw InputError(path_, field + ".counts", "must be a list of run lengths or an RLE string");
    }
    return DecodeRle(c, w, h, path_, field + ".counts");
  }
  const std::string& path() const { return path_; }

 private:
  static std::string Join(const std::string& field, const std::string& key) {
    return field.empty() ? key : field + "." + key;
  }
  std::string path_;
};

const CocoImage& ImageOf(const std::map<int, std::size_t>& index, const std::vector<CocoImage>& images,
                         int id, const std::string& source, const std::string& field) {
  const auto it = index.find(id);
  if (it == index.end()) throw InputError(source, field, "unknown image id " + std::to_string(id));
  return images[it->second];
}

// One JSON array element per line: diff-friendly and still compact.
std::string Lines(const std::vector<OrderedJson>& items) {
  std::string s = "[";
  for (std::size_t i = 0; i < items.size(); ++i) s += (i ? ",\n" : "\n") + items[i].dump();
  return s + (items.empty() ? "]" : "\n]");
}

}  // namespace

void WriteCocoGroundTruth(const std::string& path, const CocoGroundTruth& gt) {
  const std::map<int, std::size_t> images = ImageIndex(gt.images, kCoco);
  CheckGroundTruth(gt, images, kCoco);
  std::map<int, int> ids;
  for (std::size_t i = 0; i < gt.annotations.size(); ++i) {
    if (gt.annotations[i].id < 1)
      throw InputError(kCoco, Indexed("annotations", i) + ".id", "must be >= 1 (COCO ids)");
    if (!ids.emplace(gt.annotations[i].id, 0).second)
      throw InputError(kCoco, Indexed("annotations", i) + ".id",
                       "duplicate annotation id " + std::to_string(gt.annotations[i].id));
  }
  std::vector<OrderedJson> ims, anns, cats;
  for (const CocoImage& im : gt.images)
    ims.push_back({{"id", im.id}, {"width", im.width_px}, {"height", im.height_px},
                   {"file_name", im.file_name}});
  for (const CocoAnnotation& a : gt.annotations) {
    const CocoImage& im = gt.images[images.at(a.image_id)];
    OrderedJson seg;
    seg["counts"] = EncodeRle(a.mask, im.width_px, im.height_px);
    seg["size"] = {im.height_px, im.width_px};
    anns.push_back({{"id", a.id}, {"image_id", a.image_id}, {"category_id", a.category_id},
                    {"segmentation", seg}, {"area", static_cast<double>(Area(a.mask))},
                    {"bbox", MaskBbox(a.mask, im.width_px, im.height_px)},
                    {"iscrowd", a.iscrowd ? 1 : 0}});
  }
  for (const CocoCategory& c : gt.categories)
    cats.push_back({{"id", c.id}, {"name", c.name}, {"supercategory", c.name}});
  const OrderedJson info = {{"description", "mirrorcal BEV box instances"}, {"version", "1.0"}};
  const std::string text = "{\"info\": " + info.dump() + ",\n\"licenses\": [],\n\"images\": " +
                           Lines(ims) + ",\n\"annotations\": " + Lines(anns) +
                           ",\n\"categories\": " + Lines(cats) + "}\n";
  datasets::WriteFileAtomically(path, text);
}

CocoGroundTruth ReadCocoGroundTruth(const std::string& path) {
  const Reader r(path);
  const Json doc = r.Parse();
  if (!doc.is_object()) throw InputError(path, "<json>", "must be an object (COCO instances file)");
  CocoGroundTruth gt;
  gt.categories.clear();
  const Json& ims = r.Array(doc, "images", "");
  for (std::size_t i = 0; i < ims.size(); ++i) {
    const std::string f = Indexed("images", i);
    CocoImage im;
    im.id = r.IntMember(ims[i], "id", f);
    im.width_px = r.IntMember(ims[i], "width", f);
    im.height_px = r.IntMember(ims[i], "height", f);
    if (ims[i].contains("file_name")) im.file_name = r.String(ims[i]["file_name"], f + ".file_name");
    gt.images.push_back(im);
  }
  const std::map<int, std::size_t> index = ImageIndex(gt.images, path);
  const Json& cats = r.Array(doc, "categories", "");
  for (std::size_t i = 0; i < cats.size(); ++i) {
    const std::string f = Indexed("categories", i);
    CocoCategory c;
    c.id = r.IntMember(cats[i], "id", f);
    c.name = r.String(r.Member(cats[i], "name", f), f + ".name");
    gt.categories.push_back(c);
  }
  const Json& anns = r.Array(doc, "annotations", "");
  for (std::size_t i = 0; i < anns.size(); ++i) {
    const std::string f = Indexed("annotations", i);
    CocoAnnotation a;
    a.id = r.IntMember(anns[i], "id", f);
    a.image_id = r.IntMember(anns[i], "image_id", f);
    a.category_id = r.IntMember(anns[i], "category_id", f);
    if (anns[i].contains("iscrowd")) a.iscrowd = r.Flag(anns[i]["iscrowd"], f + ".iscrowd");
    const CocoImage& im = ImageOf(index, gt.images, a.image_id, path, f + ".image_id");
    a.mask = r.Segmentation(r.Member(anns[i], "segmentation", f), im, f + ".segmentation");
    gt.annotations.push_back(std::move(a));
  }
  CheckGroundTruth(gt, index, path);
  return gt;
}

void WriteCocoResults(const std::string& path, const std::vector<CocoImage>& images,
                      const std::vector<CocoDetection>& detections) {
  const std::map<int, std::size_t> index = ImageIndex(images, kCoco);
  CheckDetections(detections, images, index, kCoco);
  std::vector<OrderedJson> items;
  for (const CocoDetection& d : detections) {
    const CocoImage& im = images[index.at(d.image_id)];
    OrderedJson seg;
    seg["size"] = {im.height_px, im.width_px};
    seg["counts"] = CompressRle(EncodeRle(d.mask, im.width_px, im.height_px));
    items.push_back({{"image_id", d.image_id}, {"category_id", d.category_id},
                     {"segmentation", seg}, {"score", d.score}});
  }
  datasets::WriteFileAtomically(path, Lines(items) + "\n");
}

std::vector<CocoDetection> ReadCocoResults(const std::string& path,
                                           const std::vector<CocoImage>& images) {
  const Reader r(path);
  const Json doc = r.Parse();
  if (!doc.is_array()) throw InputError(path, "<json>", "must be an array (COCO results file)");
  const std::map<int, std::size_t> index = ImageIndex(images, "<images>");
  std::vector<CocoDetection> out;
  for (std::size_t i = 0; i < doc.size(); ++i) {
    const std::string f = Indexed("", i);
    CocoDetection d;
    d.image_id = r.IntMember(doc[i], "image_id", f);
    d.category_id = r.IntMember(doc[i], "category_id", f);
    d.score = r.Number(r.Member(doc[i], "score", f), f + ".score");
    const CocoImage& im = ImageOf(index, images, d.image_id, path, f + ".image_id");
    d.mask = r.Segmentation(r.Member(doc[i], "segmentation", f), im, f + ".segmentation");
    out.push_back(std::move(d));
  }
  return out;
}

}  // namespace mirrorcal::pipeline
