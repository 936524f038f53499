//! Hand-written FFI to libdc1394 2.x: only the calls the IIDC backend makes. No maintained Rust
//! crate wraps libdc1394, and bindgen would put libclang on the build path for a few dozen
//! declarations. Struct layouts follow `dc1394/camera.h` and `dc1394/video.h` (2.2.6).
#![allow(non_camel_case_types)]

use std::os::raw::{c_char, c_int};

pub type dc1394error_t = c_int;
pub type dc1394bool_t = u32;
pub const DC1394_SUCCESS: dc1394error_t = 0;
pub const DC1394_CAPTURE_POLICY_POLL: u32 = 673;
pub const DC1394_CAPTURE_FLAGS_DEFAULT: u32 = 0x0000_0004;
pub const DC1394_ISO_SPEED_400: u32 = 2;
pub const DC1394_ON: u32 = 1;
pub const DC1394_OFF: u32 = 0;
/// `DC1394_VIDEO_MODE_FORMAT7_0` and `_7`: the scalable (region of interest) modes.
pub const DC1394_VIDEO_MODE_FORMAT7_MIN: u32 = 88;
pub const DC1394_VIDEO_MODE_FORMAT7_MAX: u32 = 95;
/// `format7.h`: keep the camera's colour coding; use the largest packet the bus allows.
pub const DC1394_QUERY_FROM_CAMERA: i32 = -1;
pub const DC1394_USE_MAX_AVAIL: i32 = -2;
pub const DC1394_TRIGGER_MODE_0: u32 = 384;
/// `DC1394_TRIGGER_SOURCE_0` (input line 0); lines 1-3 follow, then `_SOFTWARE`.
pub const DC1394_TRIGGER_SOURCE_0: u32 = 576;
pub const DC1394_TRIGGER_SOURCE_SOFTWARE: u32 = 580;
pub const DC1394_TRIGGER_SOURCE_NUM: usize = 5;

#[repr(C)]
pub struct dc1394trigger_sources_t {
    pub num: u32,
    pub sources: [u32; DC1394_TRIGGER_SOURCE_NUM],
}

#[repr(C)]
pub struct dc1394_t {
    _private: [u8; 0],
}

#[repr(C)]
#[derive(Clone, Copy)]
pub struct dc1394camera_id_t {
    pub unit: u16,
    pub guid: u64,
}

#[repr(C)]
pub struct dc1394camera_list_t {
    pub num: u32,
    pub ids: *mut dc1394camera_id_t,
}

/// The leading fields of `dc1394camera_t`, up to the ones read here; the library owns the struct
/// and it is only ever used through a pointer.
#[repr(C)]
pub struct dc1394camera_t {
    pub guid: u64,
    pub unit: c_int,
    pub unit_spec_id: u32,
    pub unit_sw_version: u32,
    pub unit_sub_sw_version: u32,
    pub command_registers_base: u32,
    pub unit_directory: u32,
    pub unit_dependent_directory: u32,
    pub advanced_features_csr: u64,
    pub pio_control_csr: u64,
    pub sio_control_csr: u64,
    pub strobe_control_csr: u64,
    pub format7_csr: [u64; 8],
    pub iidc_version: u32,
    pub vendor: *mut c_char,
    pub model: *mut c_char,
    pub vendor_id: u32,
    pub model_id: u32,
}

#[repr(C)]
pub struct dc1394feature_modes_t {
    pub num: u32,
    pub modes: [u32; 3],
}

#[repr(C)]
pub struct dc1394video_modes_t {
    pub num: u32,
    pub modes: [u32; 32],
}

#[repr(C)]
pub struct dc1394framerates_t {
    pub num: u32,
    pub framerates: [u32; 8],
}

#[repr(C)]
pub struct dc1394video_frame_t {
    pub image: *mut u8,
    pub size: [u32; 2],
    pub position: [u32; 2],
    pub color_coding: u32,
    pub color_filter: u32,
    pub yuv_byte_order: u32,
    pub data_depth: u32,
    pub stride: u32,
    pub video_mode: u32,
    pub total_bytes: u64,
    pub image_bytes: u32,
    pub padding_bytes: u32,
    pub packet_size: u32,
    pub packets_per_frame: u32,
    pub timestamp: u64,
    pub frames_behind: u32,
    pub camera: *mut dc1394camera_t,
    pub id: u32,
    pub allocated_image_bytes: u64,
    pub little_endian: dc1394bool_t,
    pub data_in_padding: dc1394bool_t,
}

#[link(name = "dc1394")]
extern "C" {
    pub fn dc1394_format7_get_max_image_size(
        c: *mut dc1394camera_t,
        mode: u32,
        h: *mut u32,
        v: *mut u32,
    ) -> dc1394error_t;
    pub fn dc1394_format7_get_unit_size(
        c: *mut dc1394camera_t,
        mode: u32,
        h: *mut u32,
        v: *mut u32,
    ) -> dc1394error_t;
    pub fn dc1394_format7_get_unit_position(
        c: *mut dc1394camera_t,
        mode: u32,
        h: *mut u32,
        v: *mut u32,
    ) -> dc1394error_t;
    pub fn dc1394_format7_get_image_size(
        c: *mut dc1394camera_t,
        mode: u32,
        w: *mut u32,
        h: *mut u32,
    ) -> dc1394error_t;
    pub fn dc1394_format7_get_image_position(
        c: *mut dc1394camera_t,
        mode: u32,
        left: *mut u32,
        top: *mut u32,
    ) -> dc1394error_t;
    pub fn dc1394_format7_get_color_coding(
        c: *mut dc1394camera_t,
        mode: u32,
        coding: *mut u32,
    ) -> dc1394error_t;
    /// `color_coding` is an enum in the header; `DC1394_QUERY_FROM_CAMERA` (-1) is passed in it.
    pub fn dc1394_format7_set_roi(
        c: *mut dc1394camera_t,
        mode: u32,
        color_coding: c_int,
        packet_size: i32,
        left: i32,
        top: i32,
        width: i32,
        height: i32,
    ) -> dc1394error_t;
    pub fn dc1394_external_trigger_set_power(c: *mut dc1394camera_t, on: u32) -> dc1394error_t;
    pub fn dc1394_external_trigger_get_power(c: *mut dc1394camera_t, on: *mut u32)
        -> dc1394error_t;
    pub fn dc1394_external_trigger_set_mode(c: *mut dc1394camera_t, mode: u32) -> dc1394error_t;
    pub fn dc1394_external_trigger_set_source(c: *mut dc1394camera_t, src: u32) -> dc1394error_t;
    pub fn dc1394_external_trigger_get_source(
        c: *mut dc1394camera_t,
        src: *mut u32,
    ) -> dc1394error_t;
    pub fn dc1394_external_trigger_get_supported_sources(
        c: *mut dc1394camera_t,
        sources: *mut dc1394trigger_sources_t,
    ) -> dc1394error_t;
    pub fn dc1394_software_trigger_set_power(c: *mut dc1394camera_t, on: u32) -> dc1394error_t;
    pub fn dc1394_new() -> *mut dc1394_t;
    pub fn dc1394_free(d: *mut dc1394_t);
    pub fn dc1394_camera_enumerate(
        d: *mut dc1394_t,
        list: *mut *mut dc1394camera_list_t,
    ) -> dc1394error_t;
    pub fn dc1394_camera_free_list(list: *mut dc1394camera_list_t);
    pub fn dc1394_camera_new(d: *mut dc1394_t, guid: u64) -> *mut dc1394camera_t;
    pub fn dc1394_camera_free(camera: *mut dc1394camera_t);
    pub fn dc1394_reset_bus(camera: *mut dc1394camera_t) -> dc1394error_t;
    pub fn dc1394_error_get_string(error: dc1394error_t) -> *const c_char;

    pub fn dc1394_feature_is_present(
        c: *mut dc1394camera_t,
        f: u32,
        v: *mut dc1394bool_t,
    ) -> dc1394error_t;
    pub fn dc1394_feature_is_readable(
        c: *mut dc1394camera_t,
        f: u32,
        v: *mut dc1394bool_t,
    ) -> dc1394error_t;
    pub fn dc1394_feature_get_modes(
        c: *mut dc1394camera_t,
        f: u32,
        m: *mut dc1394feature_modes_t,
    ) -> dc1394error_t;
    pub fn dc1394_feature_get_mode(c: *mut dc1394camera_t, f: u32, m: *mut u32) -> dc1394error_t;
    pub fn dc1394_feature_set_mode(c: *mut dc1394camera_t, f: u32, m: u32) -> dc1394error_t;
    pub fn dc1394_feature_get_boundaries(
        c: *mut dc1394camera_t,
        f: u32,
        min: *mut u32,
        max: *mut u32,
    ) -> dc1394error_t;
    pub fn dc1394_feature_get_value(c: *mut dc1394camera_t, f: u32, v: *mut u32) -> dc1394error_t;
    pub fn dc1394_feature_set_value(c: *mut dc1394camera_t, f: u32, v: u32) -> dc1394error_t;
    pub fn dc1394_feature_whitebalance_get_value(
        c: *mut dc1394camera_t,
        ub: *mut u32,
        vr: *mut u32,
    ) -> dc1394error_t;
    pub fn dc1394_feature_whitebalance_set_value(
        c: *mut dc1394camera_t,
        ub: u32,
        vr: u32,
    ) -> dc1394error_t;
    pub fn dc1394_feature_has_absolute_control(
        c: *mut dc1394camera_t,
        f: u32,
        v: *mut dc1394bool_t,
    ) -> dc1394error_t;
    pub fn dc1394_feature_get_absolute_boundaries(
        c: *mut dc1394camera_t,
        f: u32,
        min: *mut f32,
        max: *mut f32,
    ) -> dc1394error_t;
    pub fn dc1394_feature_get_absolute_value(
        c: *mut dc1394camera_t,
        f: u32,
        v: *mut f32,
    ) -> dc1394error_t;
    pub fn dc1394_feature_set_absolute_value(
        c: *mut dc1394camera_t,
        f: u32,
        v: f32,
    ) -> dc1394error_t;
    pub fn dc1394_feature_set_absolute_control(
        c: *mut dc1394camera_t,
        f: u32,
        on: u32,
    ) -> dc1394error_t;

    pub fn dc1394_video_get_supported_modes(
        c: *mut dc1394camera_t,
        m: *mut dc1394video_modes_t,
    ) -> dc1394error_t;
    pub fn dc1394_video_get_supported_framerates(
        c: *mut dc1394camera_t,
        mode: u32,
        f: *mut dc1394framerates_t,
    ) -> dc1394error_t;
    pub fn dc1394_video_get_mode(c: *mut dc1394camera_t, mode: *mut u32) -> dc1394error_t;
    pub fn dc1394_video_set_mode(c: *mut dc1394camera_t, mode: u32) -> dc1394error_t;
    pub fn dc1394_video_get_framerate(c: *mut dc1394camera_t, f: *mut u32) -> dc1394error_t;
    pub fn dc1394_video_set_framerate(c: *mut dc1394camera_t, f: u32) -> dc1394error_t;
    pub fn dc1394_video_set_iso_speed(c: *mut dc1394camera_t, s: u32) -> dc1394error_t;
    pub fn dc1394_video_set_transmission(c: *mut dc1394camera_t, on: u32) -> dc1394error_t;
    pub fn dc1394_capture_setup(c: *mut dc1394camera_t, buffers: u32, flags: u32) -> dc1394error_t;
    pub fn dc1394_capture_stop(c: *mut dc1394camera_t) -> dc1394error_t;
    pub fn dc1394_capture_dequeue(
        c: *mut dc1394camera_t,
        policy: u32,
        frame: *mut *mut dc1394video_frame_t,
    ) -> dc1394error_t;
    pub fn dc1394_capture_enqueue(
        c: *mut dc1394camera_t,
        frame: *mut dc1394video_frame_t,
    ) -> dc1394error_t;
}
