// vio_gym's bridge to OpenVINS's VioManager (ov_msckf), exposed to Python with pybind11.
//
// It is a thin layer: construct a VioManager from an estimator_config.yaml (which names
// its Kalibr files), feed IMU samples and stereo pairs, and read the IMU state back. All
// conventions are converted on the Python side (vio_gym_adapters.openvins.state): this
// file hands out OpenVINS's own numbers -- the JPL quaternion q_GtoI, p_IinG in the
// OpenVINS global frame G, and the pose covariance in OpenVINS's error-state order.
//
// OpenVINS is GPL-3.0 and is built from the user's source tree by `vio-gym build
// openvins`; this file includes its headers and links its library, and copies none of it.

#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <Eigen/Dense>
#include <opencv2/core.hpp>

#include "core/VioManager.h"
#include "core/VioManagerOptions.h"
#include "state/State.h"
#include "state/StateHelper.h"
#include "types/IMU.h"
#include "types/PoseJPL.h"
#include "types/Vec.h"
#include "utils/opencv_yaml_parse.h"
#include "utils/print.h"
#include "utils/quat_ops.h"
#include "utils/sensor_data.h"

namespace py = pybind11;
using U8Image = py::array_t<uint8_t, py::array::c_style | py::array::forcecast>;
using F64Array = py::array_t<double, py::array::c_style | py::array::forcecast>;

namespace {

cv::Mat to_mat(const U8Image &img, const char *what) {
  if (img.ndim() != 2) {
    throw std::invalid_argument(std::string(what) + " must be a 2-D uint8 image");
  }
  // OpenVINS keeps the previous image inside its tracker: hand it its own copy
  cv::Mat view((int)img.shape(0), (int)img.shape(1), CV_8UC1, const_cast<uint8_t *>(img.data()));
  return view.clone();
}

class Bridge {
public:
  // config_path: estimator_config.yaml (its relative_config_* keys name the Kalibr files)
  explicit Bridge(const std::string &config_path) {
    auto parser = std::make_shared<ov_core::YamlParser>(config_path, false);
    if (!parser->successful()) {
      throw std::runtime_error("OpenVINS cannot open its config " + config_path);
    }
    std::string verbosity = "INFO";
    parser->parse_config("verbosity", verbosity);
    ov_core::Printer::setPrintLevel(verbosity);
    ov_msckf::VioManagerOptions params;
    params.print_and_load(parser);
    // one episode is one thread of computation: the initialiser runs inline, not detached
    params.use_multi_threading_subs = false;
    params.use_multi_threading_pubs = false;
    if (!parser->successful()) {
      throw std::runtime_error("OpenVINS could not read every parameter of " + config_path +
                               " (its log names the missing ones)");
    }
    manager_ = std::make_shared<ov_msckf::VioManager>(params);
    num_cameras_ = params.state_options.num_cameras;
  }

  // samples: (N, 7) rows [t, wx, wy, wz, ax, ay, az] (s, rad/s, m/s^2, IMU frame)
  void feed_imu(const F64Array &samples) {
    if (samples.ndim() != 2 || samples.shape(1) != 7) {
      throw std::invalid_argument("IMU samples must have shape (N, 7)");
    }
    auto r = samples.unchecked<2>();
    for (py::ssize_t i = 0; i < r.shape(0); ++i) {
      ov_core::ImuData m;
      m.timestamp = r(i, 0);
      m.wm << r(i, 1), r(i, 2), r(i, 3);
      m.am << r(i, 4), r(i, 5), r(i, 6);
      manager_->feed_measurement_imu(m);
    }
  }

  // a stereo pair at camera time t (s); masks: 255 where OpenVINS must not track
  void feed_stereo(double t, const U8Image &left, const U8Image &right, py::object mask_left,
                   py::object mask_right) {
    ov_core::CameraData m;
    m.timestamp = t;
    m.sensor_ids = {0, 1};
    m.images = {to_mat(left, "left"), to_mat(right, "right")};
    m.masks = {mask_or_zero(mask_left, m.images[0], "mask_left"),
               mask_or_zero(mask_right, m.images[1], "mask_right")};
    py::gil_scoped_release release;
    manager_->feed_measurement_camera(m);
  }

  bool initialized() { return manager_->initialized(); }

  double initialized_time() { return manager_->initialized_time(); }

  // OpenVINS's IMU state and what the filter holds, as plain numbers
  py::dict state() {
    auto s = manager_->get_state();
    py::dict out;
    out["timestamp"] = s->_timestamp;
    out["q_GtoI"] = Eigen::Vector4d(s->_imu->quat());   // JPL, [x y z w]
    out["p_IinG"] = Eigen::Vector3d(s->_imu->pos());
    out["v_IinG"] = Eigen::Vector3d(s->_imu->vel());
    out["bias_g"] = Eigen::Vector3d(s->_imu->bias_g());
    out["bias_a"] = Eigen::Vector3d(s->_imu->bias_a());
    out["num_slam"] = (int)s->_features_SLAM.size();
    out["num_msckf"] = (int)manager_->get_good_features_MSCKF().size();
    out["num_clones"] = (int)s->_clones_IMU.size();
    out["state_size"] = s->max_covariance_size();
    out["dt_cam_to_imu"] = s->_calib_dt_CAMtoIMU->value()(0);
    std::vector<Eigen::VectorXd> intrinsics;
    for (int i = 0; i < num_cameras_; ++i) {
      intrinsics.push_back(s->_cam_intrinsics.at(i)->value());
    }
    out["cam_intrinsics"] = intrinsics;
    if (manager_->initialized()) {
      std::vector<std::shared_ptr<ov_type::Type>> pose = {s->_imu->pose()};
      // 6x6: orientation error (rad, JPL: IMU frame) then position (m, frame G)
      out["pose_covariance"] = Eigen::MatrixXd(ov_msckf::StateHelper::get_marginal_covariance(s, pose));
    } else {
      out["pose_covariance"] = py::none();
    }
    return out;
  }

private:
  static cv::Mat mask_or_zero(const py::object &mask, const cv::Mat &image, const char *what) {
    if (mask.is_none()) {
      return cv::Mat::zeros(image.rows, image.cols, CV_8UC1);
    }
    cv::Mat m = to_mat(mask.cast<U8Image>(), what);
    if (m.rows != image.rows || m.cols != image.cols) {
      throw std::invalid_argument(std::string(what) + " must have the image's shape");
    }
    return m;
  }

  std::shared_ptr<ov_msckf::VioManager> manager_;
  int num_cameras_ = 0;
};

} // namespace

PYBIND11_MODULE(_ov_bridge, m) {
  m.doc() = "vio_gym's bridge to OpenVINS's VioManager";
  py::class_<Bridge>(m, "VioManager")
      .def(py::init<const std::string &>(), py::arg("config_path"))
      .def("feed_imu", &Bridge::feed_imu, py::arg("samples"))
      .def("feed_stereo", &Bridge::feed_stereo, py::arg("t"), py::arg("left"), py::arg("right"),
           py::arg("mask_left") = py::none(), py::arg("mask_right") = py::none())
      .def("initialized", &Bridge::initialized)
      .def("initialized_time", &Bridge::initialized_time)
      .def("state", &Bridge::state);
  // OpenVINS's own rotation-matrix -> JPL quaternion, so tests can check vio_gym's reading
  m.def(
      "rot_2_quat", [](const Eigen::Matrix3d &R) { return Eigen::Vector4d(ov_core::rot_2_quat(R)); },
      py::arg("R_GtoI"));
  m.def(
      "quat_2_rot", [](const Eigen::Vector4d &q) { return Eigen::Matrix3d(ov_core::quat_2_Rot(q)); },
      py::arg("q_GtoI"));
}
