// vio_gym's native plug-in kit: the one header a C++ VIO's bridge includes.
//
// A bridge is a class with four members -- the mapping of a system's API, nothing else:
//
//   struct MyVio {
//     explicit MyVio(const std::string &config_path);      // configure (a YAML file the
//                                                          //   Python side wrote per episode)
//     void feed_imu(const vio_gym::ImuSample &s);          // one IMU sample (IMU frame)
//     void feed_stereo(double t, const cv::Mat &left,      // a stereo pair at camera time t
//                      const cv::Mat &right);              //   (CV_8UC1, the bridge's own copies)
//     vio_gym::State state() const;                        // status, T_world_body, diagnostics
//   };
//   VIO_GYM_BRIDGE(_my_bridge, MyVio) {}                   // the module; {} may add more defs
//
// The macro makes a pybind11 extension module whose class ``Estimator`` is what
// ``vio_gym_adapters.native.NativeEstimator`` drives in its worker process: a crash, an
// ``exit()`` or a hang there is a failed episode, never the sweep's end. Images arrive as
// the bridge's own copies (a tracker may keep the previous one); the GIL is released while
// a stereo pair is processed. ``state()`` may also return a ``pybind11::dict`` of the
// system's own numbers, converted on the Python side (OpenVINS does); plain values
// (numbers, strings, ``as_list``/``as_rows`` of Eigen values) are the cheapest to send.
//
// The kit times the system's own calls (the four members' feed_imu and feed_stereo, not
// the conversions around them): the state the Python side reads carries
// ``system_cpu_seconds`` (process CPU time, every thread) and ``system_wall_seconds``
// (steady clock) summed over the episode, so an adapter's overhead -- IPC, copies,
// settings, the state's conversion -- is the step's cost minus these; and
// ``state_cpu_seconds``, the CPU time of the state() calls themselves.
//
// Build it with VioGymNative.cmake's ``vio_gym_add_bridge(TARGET SOURCES ...)``.
#pragma once

#include <chrono>
#include <cstdint>
#include <cstring>
#include <ctime>
#include <map>
#include <stdexcept>
#include <string>
#include <vector>

#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <Eigen/Dense>
#include <opencv2/core.hpp>

// Bumped when the contract between this header and the Python side changes.
#define VIO_GYM_NATIVE_ABI 1

namespace vio_gym {

namespace py = pybind11;
using U8Image = py::array_t<std::uint8_t, py::array::c_style | py::array::forcecast>;
using F64Array = py::array_t<double, py::array::c_style | py::array::forcecast>;

// One IMU sample: time (s), angular rate (rad/s), specific force (m/s^2), IMU frame.
struct ImuSample {
  double t = 0.0;
  Eigen::Vector3d gyro = Eigen::Vector3d::Zero();
  Eigen::Vector3d accel = Eigen::Vector3d::Zero();
};

// vio_gym.estimator.Status's values.
enum class Tracking : int { OK = 0, NOT_INITIALIZED = 1, LOST = 2 };

// What the system believes after the last stereo pair.
struct State {
  Tracking status = Tracking::NOT_INITIALIZED;
  // the IMU (body) pose in the system's world frame: p_world = T_world_body * p_body
  Eigen::Matrix4d T_world_body = Eigen::Matrix4d::Identity();
  // numbers worth logging per frame (features tracked, keyframes, ...)
  std::map<std::string, double> diagnostics;
};

// A 2-D uint8 array as the bridge's own cv::Mat (a copy: Python may reuse its buffer).
inline cv::Mat to_mat(const U8Image &img, const char *what) {
  if (img.ndim() != 2) {
    throw std::invalid_argument(std::string(what) + " must be a 2-D uint8 image");
  }
  cv::Mat view((int)img.shape(0), (int)img.shape(1), CV_8UC1, const_cast<std::uint8_t *>(img.data()));
  return view.clone();
}

// (N, 7) rows [t, wx, wy, wz, ax, ay, az] as samples.
inline std::vector<ImuSample> imu_samples(const F64Array &rows) {
  if (rows.ndim() != 2 || rows.shape(1) != 7) {
    throw std::invalid_argument("IMU samples must have shape (N, 7)");
  }
  auto r = rows.unchecked<2>();
  std::vector<ImuSample> out((size_t)r.shape(0));
  for (py::ssize_t i = 0; i < r.shape(0); ++i) {
    out[(size_t)i].t = r(i, 0);
    out[(size_t)i].gyro << r(i, 1), r(i, 2), r(i, 3);
    out[(size_t)i].accel << r(i, 4), r(i, 5), r(i, 6);
  }
  return out;
}

// Eigen values as plain Python lists: a state crosses to the adapter's process every frame,
// and a list of floats is several times cheaper to make, pickle and unpickle than an array.
// A vector (or one row or column) as [x0, x1, ...]:
template <class D> py::list as_list(const Eigen::MatrixBase<D> &v) {
  py::list out((size_t)v.size());
  for (Eigen::Index i = 0; i < v.size(); ++i) {
    out[(size_t)i] = py::float_((double)v.derived().coeff(i));
  }
  return out;
}

// A matrix as its rows, [[m00, m01, ...], [m10, ...], ...]:
template <class D> py::list as_rows(const Eigen::MatrixBase<D> &m) {
  py::list out((size_t)m.rows());
  for (Eigen::Index r = 0; r < m.rows(); ++r) {
    out[(size_t)r] = as_list(m.row(r));
  }
  return out;
}

inline py::dict to_py(const State &s) {
  py::dict out;
  out["status"] = (int)s.status;
  out["T_world_body"] = as_rows(s.T_world_body);
  out["diagnostics"] = s.diagnostics;
  return out;
}

inline py::dict to_py(py::dict d) { return d; }

// The time spent inside the system's own calls, summed over an episode.
struct SystemClock {
  double cpu_seconds = 0.0;   // CLOCK_PROCESS_CPUTIME_ID: the system's threads too
  double wall_seconds = 0.0;  // steady clock
  long calls = 0;

  static double process_cpu() {
    timespec ts{};
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
  }

  // run f() and add its time
  template <class F> void time(F &&f) {
    const double c0 = process_cpu();
    const auto w0 = std::chrono::steady_clock::now();
    f();
    wall_seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - w0).count();
    cpu_seconds += process_cpu() - c0;
    ++calls;
  }
};

// A bridge class and its clock: what the module's ``Estimator`` holds.
template <class E> struct Timed {
  explicit Timed(const std::string &config_path) : system(config_path) {}
  E system;
  SystemClock clock;        // feed_imu and feed_stereo
  SystemClock state_clock;  // state() (the bridge's reading of the system, before this call's)
};

// The bound members' bodies, shared by the one-call ``step`` and the separate calls.
template <class E> void feed_imu_rows(Timed<E> &e, const F64Array &rows) {
  const std::vector<ImuSample> samples = imu_samples(rows);
  e.clock.time([&] {
    for (const ImuSample &s : samples) {
      e.system.feed_imu(s);
    }
  });
}

template <class E> void feed_pair(Timed<E> &e, double t, const U8Image &left, const U8Image &right) {
  cv::Mat l = to_mat(left, "left"), r = to_mat(right, "right");
  py::gil_scoped_release release;
  e.clock.time([&] { e.system.feed_stereo(t, l, r); });
}

template <class E> py::dict timed_state(Timed<E> &e) {
  py::dict out;
  e.state_clock.time([&] { out = to_py(e.system.state()); });
  out["system_cpu_seconds"] = e.clock.cpu_seconds;
  out["system_wall_seconds"] = e.clock.wall_seconds;
  out["state_cpu_seconds"] = e.state_clock.cpu_seconds;
  return out;
}

// A frame as the kit's worker receives it (vio_gym_adapters.native.bridge_worker.STEP_HEADER,
// pack_step): t (s, float64); the number of IMU rows and the left and right images' rows
// and cols (uint32); 4 bytes of padding; then the IMU rows, 7 float64 each [t wx wy wz ax
// ay az]; native byte order. The pair is in the shared frame buffer: left, then right.
struct PackedStep {
  double t;
  std::uint32_t rows, left_h, left_w, right_h, right_w, padding;
};
static_assert(sizeof(PackedStep) == 32, "the packed step's header is 32 bytes");

// step_packed's body: the same calls as feed_imu (if there are rows), feed_stereo, state().
template <class E> py::dict packed_step(Timed<E> &e, const py::buffer &request, const py::buffer &frames) {
  const py::buffer_info req = request.request(), buf = frames.request();
  const size_t req_bytes = (size_t)(req.size * req.itemsize), buf_bytes = (size_t)(buf.size * buf.itemsize);
  PackedStep h{};
  if (req_bytes < sizeof h) {
    throw std::invalid_argument("a packed step shorter than its header");
  }
  std::memcpy(&h, req.ptr, sizeof h);
  if (req_bytes != sizeof h + (size_t)h.rows * 7 * sizeof(double)) {
    throw std::invalid_argument("a packed step whose size is not its header's IMU rows");
  }
  const size_t left_bytes = (size_t)h.left_h * h.left_w, right_bytes = (size_t)h.right_h * h.right_w;
  if (left_bytes + right_bytes > buf_bytes) {
    throw std::invalid_argument("a packed step's images do not fit the shared frame buffer");
  }
  if (h.rows > 0) {
    std::vector<ImuSample> samples(h.rows);
    const char *p = static_cast<const char *>(req.ptr) + sizeof h;
    for (std::uint32_t i = 0; i < h.rows; ++i) {
      double r[7];
      std::memcpy(r, p + (size_t)i * sizeof r, sizeof r);
      samples[i].t = r[0];
      samples[i].gyro << r[1], r[2], r[3];
      samples[i].accel << r[4], r[5], r[6];
    }
    e.clock.time([&] {
      for (const ImuSample &s : samples) {
        e.system.feed_imu(s);
      }
    });
  }
  std::uint8_t *pixels = static_cast<std::uint8_t *>(buf.ptr);
  // the bridge's own copies: the adapter overwrites the buffer with the next frame
  cv::Mat l = cv::Mat((int)h.left_h, (int)h.left_w, CV_8UC1, pixels).clone();
  cv::Mat r = cv::Mat((int)h.right_h, (int)h.right_w, CV_8UC1, pixels + left_bytes).clone();
  {
    py::gil_scoped_release release;
    e.clock.time([&] { e.system.feed_stereo(h.t, l, r); });
  }
  return timed_state(e);
}

// Bind ``E`` (the four members above) as the module's class ``name``. Besides the four
// members (``feed_imu`` taking all of a frame's samples), ``step(t, imu, left, right)`` does
// a frame's work in one call -- the IMU rows (if any), the pair, then the state -- and
// ``step_packed(request, frames)`` does it from the kit's packed request (PackedStep) and
// its shared frame buffer, which is what the kit's worker calls: one crossing into C++ per
// frame, no arrays made.
template <class E> py::class_<Timed<E>> bind_estimator(py::module_ &m, const char *name = "Estimator") {
  using T = Timed<E>;
  return py::class_<T>(m, name)
      .def(py::init<const std::string &>(), py::arg("config_path"))
      .def("feed_imu", [](T &e, const F64Array &rows) { feed_imu_rows(e, rows); }, py::arg("samples"))
      .def(
          "feed_stereo", [](T &e, double t, const U8Image &left, const U8Image &right) { feed_pair(e, t, left, right); },
          py::arg("t"), py::arg("left"), py::arg("right"))
      .def("state", [](T &e) { return timed_state(e); })
      .def(
          "step",
          [](T &e, double t, const F64Array &imu, const U8Image &left, const U8Image &right) {
            if (imu.ndim() != 2 || imu.shape(0) > 0) {  // (0, 7): no samples, as the worker skips them
              feed_imu_rows(e, imu);
            }
            feed_pair(e, t, left, right);
            return timed_state(e);
          },
          py::arg("t"), py::arg("imu"), py::arg("left"), py::arg("right"))
      .def(
          "step_packed", [](T &e, const py::buffer &request, const py::buffer &frames) { return packed_step(e, request, frames); },
          py::arg("request"), py::arg("frames"));
}

} // namespace vio_gym

// The bridge module ``name`` with ``Class`` bound as ``Estimator``; the braces that follow
// are a function body ``(pybind11::module_ &m)`` for further definitions (may be empty).
#define VIO_GYM_BRIDGE(name, Class)                                                               \
  static void vio_gym_bridge_extras_(pybind11::module_ &m);                                       \
  PYBIND11_MODULE(name, m) {                                                                      \
    m.attr("vio_gym_native_abi") = VIO_GYM_NATIVE_ABI;                                            \
    vio_gym::bind_estimator<Class>(m);                                                            \
    vio_gym_bridge_extras_(m);                                                                    \
  }                                                                                               \
  static void vio_gym_bridge_extras_(pybind11::module_ &m)
