// The hostile requests of issue 19's probes, sent to a real granflow-server
// with the raw gRPC stub (the client's command line cannot carry a 4 MB
// label or 100,000 snapshot fields): each must be refused with its status
// code, a message that starts with the field it concerns and stays short, and
// nothing may be queued. Prints one line per case; exit 0 when all hold.
//
//   hostile_client HOST:PORT
#include <grpcpp/grpcpp.h>

#include <chrono>
#include <cstdint>
#include <cstdio>
#include <functional>
#include <string>
#include <vector>

#include "granflow/v1/service.grpc.pb.h"

namespace v1 = granflow::v1;

namespace {

v1::Scene quick() {
  v1::Scene s;
  s.set_name("quick");
  s.mutable_gravity()->set_y(-1);
  auto* large = s.add_species();
  large->set_name("large");
  large->set_diameter(1);
  auto* small = s.add_species();
  small->set_name("small");
  small->set_diameter(0.5);
  auto* law = s.mutable_contacts()->mutable_default_law()->mutable_linear();
  law->set_k_n(2000);
  law->set_gamma_n(20);
  law->set_mu(0.5);
  s.mutable_run()->set_time_step(0.001);
  s.mutable_run()->set_duration(1);
  s.mutable_run()->set_output_interval(0.1);
  auto* c = s.mutable_channel();
  c->set_width(8);
  c->set_height(12);
  c->set_depth(3);
  c->set_slot_width(2);
  for (const char* name : {"large", "small"}) {
    auto* n = c->add_counts();
    n->set_species(name);
    n->set_count(30);
  }
  c->set_seed(3);
  c->set_settle_kinetic_energy(1e6);
  c->set_settle_check_interval(0.01);
  return s;
}

v1::SubmitJobRequest with_scene(const std::function<void(v1::Scene&)>& change) {
  v1::SubmitJobRequest r;
  *r.mutable_scene() = quick();
  change(*r.mutable_scene());
  return r;
}

struct Case {
  std::string finding;  // as the issue put it
  std::function<grpc::Status(v1::Granflow::Stub&, grpc::ClientContext&)> call;
  grpc::StatusCode code;
  std::string field;  // the message's start
};

grpc::Status submit(v1::Granflow::Stub& stub, grpc::ClientContext& ctx,
                    const v1::SubmitJobRequest& r) {
  v1::Job out;
  return stub.SubmitJob(&ctx, r, &out);
}

// A summary fetch of an unknown job with the request changed: the refusal
// comes before the job is looked up.
grpc::Status fetch(v1::Granflow::Stub& stub, grpc::ClientContext& ctx,
                   const std::function<void(v1::FetchResultRequest&)>& change) {
  v1::FetchResultRequest r;
  r.set_id("j000000000000");
  r.set_file("summary");
  change(r);
  auto reader = stub.FetchResult(&ctx, r);
  v1::ResultChunk chunk;
  while (reader->Read(&chunk)) {
  }
  return reader->Finish();
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 2) {
    std::fprintf(stderr, "usage: hostile_client HOST:PORT\n");
    return 2;
  }
  auto channel = grpc::CreateChannel(argv[1], grpc::InsecureChannelCredentials());
  auto stub = v1::Granflow::NewStub(channel);
  using C = grpc::StatusCode;
  auto scene_case = [](std::string finding, std::function<void(v1::Scene&)> change, C code,
                       std::string field) {
    return Case{std::move(finding),
                [change](v1::Granflow::Stub& s, grpc::ClientContext& c) {
                  return submit(s, c, with_scene(change));
                },
                code, std::move(field)};
  };
  auto request_case = [](std::string finding, std::function<void(v1::SubmitJobRequest&)> change,
                         C code, std::string field) {
    return Case{std::move(finding),
                [change](v1::Granflow::Stub& s, grpc::ClientContext& c) {
                  v1::SubmitJobRequest r = with_scene([](v1::Scene&) {});
                  change(r);
                  return submit(s, c, r);
                },
                code, std::move(field)};
  };
  const std::vector<Case> cases = {
      scene_case(
          "run.duration 1e16", [](v1::Scene& s) { s.mutable_run()->set_duration(1e16); },
          C::INVALID_ARGUMENT, "scene.run.duration: "),
      scene_case(
          "run.duration 1e300 (\"done: 10 steps\")",
          [](v1::Scene& s) { s.mutable_run()->set_duration(1e300); }, C::INVALID_ARGUMENT,
          "scene.run.duration: "),
      scene_case(
          "run.time_step 1e-300 (\"done: 1 steps\")",
          [](v1::Scene& s) { s.mutable_run()->set_time_step(1e-300); }, C::INVALID_ARGUMENT,
          "scene.run.duration: "),
      request_case(
          "a preset depth >= 1e18",
          [](v1::SubmitJobRequest& r) {
            r.mutable_preset()->set_name("no-insert");
            r.mutable_preset()->set_depth(1e18);
          },
          C::INVALID_ARGUMENT, "preset.depth: "),
      scene_case(
          "grain counts summing past 2^64",
          [](v1::Scene& s) {
            for (auto& n : *s.mutable_channel()->mutable_counts()) n.set_count(UINT64_MAX);
          },
          C::RESOURCE_EXHAUSTED, "scene: "),
      scene_case(
          "output_interval 1e-300 (a frame every step)",
          [](v1::Scene& s) { s.mutable_run()->set_output_interval(1e-300); }, C::INVALID_ARGUMENT,
          "scene.run.output_interval: "),
      request_case(
          "threads 2^31", [](v1::SubmitJobRequest& r) { r.set_threads(2147483648u); },
          C::INVALID_ARGUMENT, "threads: "),
      request_case(
          "threads 2^32 - 1", [](v1::SubmitJobRequest& r) { r.set_threads(4294967295u); },
          C::INVALID_ARGUMENT, "threads: "),
      request_case(
          "an empty Scene {} (0 grains, SUCCEEDED)",
          [](v1::SubmitJobRequest& r) { r.mutable_scene()->Clear(); }, C::INVALID_ARGUMENT,
          "scene: the scene holds no grain"),
      request_case(
          "measure.bin_size 0.0003 on a small channel (5 GB in 20 s)",
          [](v1::SubmitJobRequest& r) { r.mutable_measure()->set_bin_size(0.0003); },
          C::RESOURCE_EXHAUSTED, "measure.bin_size: "),
      scene_case(
          "20,000 species in a 400 KB request (20 CPU-s)",
          [](v1::Scene& s) {
            for (int i = 0; i < 20000; ++i) {
              auto* sp = s.add_species();
              sp->set_name(std::string("s").append(std::to_string(i)));
              sp->set_diameter(0.5);
            }
          },
          C::INVALID_ARGUMENT, "scene.species: "),
      request_case(
          "a label of ~4 MB (stored twice, logged whole)",
          [](v1::SubmitJobRequest& r) { r.set_label(std::string(4000000, 'x')); },
          C::INVALID_ARGUMENT, "label: 4000000 bytes"),
      request_case(
          "a label with a newline (a forged log line)",
          [](v1::SubmitJobRequest& r) { r.set_label("x\n[info] job j0 succeeded"); },
          C::INVALID_ARGUMENT, "label: "),
      request_case(
          "a label with an ANSI escape and a NUL",
          [](v1::SubmitJobRequest& r) { r.set_label(std::string("\x1b[2J\0", 5)); },
          C::INVALID_ARGUMENT, "label: "),
      request_case(
          "a request id of 8 KB",
          [](v1::SubmitJobRequest& r) { r.set_request_id(std::string(8192, 'r')); },
          C::INVALID_ARGUMENT, "request_id: "),
      request_case(
          "100,000 snapshot fields (the engine's exec failed)",
          [](v1::SubmitJobRequest& r) {
            for (int i = 0; i < 100000; ++i) r.add_snapshot_fields("ux");
          },
          C::INVALID_ARGUMENT, "snapshot_fields: "),
      scene_case(
          "k_n 1e300 (accepted, queued, then failed)",
          [](v1::Scene& s) {
            s.mutable_contacts()->mutable_default_law()->mutable_linear()->set_k_n(1e300);
          },
          C::INVALID_ARGUMENT, "scene.run.time_step: "),
      scene_case(
          "256 species of 64-byte names and one unknown (a 17 kB refusal)",
          [](v1::Scene& s) {
            for (int i = 0; i < 254; ++i) {
              auto* sp = s.add_species();
              std::string name = std::to_string(i);
              sp->set_name(name.append(64 - name.size(), 'x'));
            }
            s.mutable_channel()->mutable_counts(0)->set_species(std::string(64, 'u'));
          },
          C::INVALID_ARGUMENT, "scene.channel.counts[0].species: "),
      scene_case(
          "Hertz-Mindlin youngs_modulus 5e307 (the guard overflowed: NaN at step 100)",
          [](v1::Scene& s) {
            s.mutable_contacts()
                ->mutable_default_law()
                ->mutable_hertz_mindlin()
                ->set_youngs_modulus(5e307);
          },
          C::INVALID_ARGUMENT, "scene.run.time_step: "),
      scene_case(
          "Hertz-Mindlin youngs_modulus 1.5e308",
          [](v1::Scene& s) {
            s.mutable_contacts()
                ->mutable_default_law()
                ->mutable_hertz_mindlin()
                ->set_youngs_modulus(1.5e308);
          },
          C::INVALID_ARGUMENT, "scene.run.time_step: "),
      scene_case(
          "diameter 1e-300 (accepted, queued, then failed)",
          [](v1::Scene& s) { s.mutable_species(1)->set_diameter(1e-300); }, C::INVALID_ARGUMENT,
          "scene."),
      Case{"an id of 8 KB (RESOURCE_EXHAUSTED on metadata, not NOT_FOUND)",
           [](v1::Granflow::Stub& s, grpc::ClientContext& c) {
             v1::GetJobRequest r;
             r.set_id(std::string(8192, 'j'));
             v1::Job out;
             return s.GetJob(&c, r, &out);
           },
           C::INVALID_ARGUMENT, "id: 8192 bytes"},
      Case{"a name of 8 KB in a cancel",
           [](v1::Granflow::Stub& s, grpc::ClientContext& c) {
             v1::CancelJobRequest r;
             r.set_id(std::string(8192, 'j'));
             v1::Job out;
             return s.CancelJob(&c, r, &out);
           },
           C::INVALID_ARGUMENT, "id: 8192 bytes"},
      Case{"100,000 frame fields in a fetch",
           [](v1::Granflow::Stub& s, grpc::ClientContext& c) {
             return fetch(s, c, [](v1::FetchResultRequest& r) {
               for (int i = 0; i < 100000; ++i) r.add_frame_fields("ux");
             });
           },
           C::INVALID_ARGUMENT, "frame_fields: 100000 entries"},
      Case{"a frame field of 8 KB in a fetch",
           [](v1::Granflow::Stub& s, grpc::ClientContext& c) {
             return fetch(s, c, [](v1::FetchResultRequest& r) {
               r.add_frame_fields("ux");
               r.add_frame_fields(std::string(8192, 'u'));
             });
           },
           C::INVALID_ARGUMENT, "frame_fields[1]: 8192 bytes"},
      Case{"a frame field that is a path",
           [](v1::Granflow::Stub& s, grpc::ClientContext& c) {
             return fetch(
                 s, c, [](v1::FetchResultRequest& r) { r.add_frame_fields("../../etc/passwd"); });
           },
           C::INVALID_ARGUMENT, "frame_fields[0]: unknown field"},
      Case{"a partial result file that is not the summary",
           [](v1::Granflow::Stub& s, grpc::ClientContext& c) {
             return fetch(s, c, [](v1::FetchResultRequest& r) {
               r.set_file("h5");
               r.set_partial(true);
             });
           },
           C::INVALID_ARGUMENT, "partial: only with file \"summary\""},
  };
  int failures = 0;
  for (const Case& k : cases) {
    grpc::ClientContext ctx;
    ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(30));
    const auto t0 = std::chrono::steady_clock::now();
    const grpc::Status s = k.call(*stub, ctx);
    const double seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    const std::string& m = s.error_message();
    const bool ok = s.error_code() == k.code && m.rfind(k.field, 0) == 0 && m.size() < 1200;
    failures += ok ? 0 : 1;
    std::printf("%s %s -> %d %s (%.3f s)\n", ok ? "ok  " : "FAIL", k.finding.c_str(),
                s.error_code(), m.substr(0, 160).c_str(), seconds);
  }
  // Nothing was queued, and the server serves on.
  grpc::ClientContext ctx;
  ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(10));
  v1::ListJobsResponse list;
  const grpc::Status s = stub->ListJobs(&ctx, v1::ListJobsRequest(), &list);
  if (!s.ok() || list.jobs_size() != 0) {
    std::printf("FAIL after the cases: ListJobs %d, %d jobs\n", s.error_code(), list.jobs_size());
    ++failures;
  }
  std::printf("%d of %zu cases refused as they should be\n",
              static_cast<int>(cases.size()) - failures, cases.size());
  return failures == 0 ? 0 : 1;
}
