// The client's command line (client/args.hpp): what each command sends, and
// errors that name the flag and what is wrong with its value.
#include <gtest/gtest.h>

#include <cstdlib>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "args.hpp"

namespace granflow::client {
namespace {

Invocation parse(std::vector<std::string> args, std::optional<std::string> env = std::nullopt) {
  return parse_command_line(args, std::move(env));
}

// The UsageError's message for a command line that must be refused.
std::string refusal(std::vector<std::string> args) {
  try {
    parse(std::move(args));
  } catch (const UsageError& e) {
    return e.what();
  }
  return "(accepted)";
}

TEST(ClientArgs, PresetOverridesFillPresetSpec) {
  const Invocation inv =
      parse({"submit", "--preset", "two-inserts-L15", "--depth", "3", "--duration", "50",
             "--output-interval=2.5", "--seed", "18446744073709551615"});
  ASSERT_EQ(inv.command, Command::kSubmit);
  ASSERT_TRUE(inv.submit.has_preset());
  const v1::PresetSpec& p = inv.submit.preset();
  EXPECT_EQ(p.name(), "two-inserts-L15");
  ASSERT_TRUE(p.has_depth());
  EXPECT_EQ(p.depth(), 3.0);
  EXPECT_EQ(p.duration(), 50.0);
  EXPECT_EQ(p.output_interval(), 2.5);
  EXPECT_EQ(p.seed(), 18446744073709551615ull);
  EXPECT_FALSE(p.has_inserts());
  EXPECT_TRUE(inv.scene_path.empty());
}

TEST(ClientArgs, AbsentOverridesStayAbsent) {
  // Absent means "the preset's value" on the server; 0 would be a different request.
  const v1::PresetSpec p = parse({"submit", "--preset", "no-insert"}).submit.preset();
  EXPECT_FALSE(p.has_depth());
  EXPECT_FALSE(p.has_duration());
  EXPECT_FALSE(p.has_output_interval());
  EXPECT_FALSE(p.has_seed());
  EXPECT_FALSE(p.has_inserts());
}

TEST(ClientArgs, InsertFlagsFillInsertOverride) {
  const v1::PresetSpec p =
      parse({"submit", "--preset", "no-insert", "--inserts", "2", "--insert-diameter", "10",
             "--insert-height", "30", "--insert-x", "12.5,37.5"})
          .submit.preset();
  ASSERT_TRUE(p.has_inserts());
  EXPECT_EQ(p.inserts().count(), 2u);
  EXPECT_EQ(p.inserts().diameter(), 10.0);
  EXPECT_EQ(p.inserts().height(), 30.0);
  ASSERT_EQ(p.inserts().x_size(), 2);
  EXPECT_EQ(p.inserts().x(0), 12.5);
  EXPECT_EQ(p.inserts().x(1), 37.5);
}

TEST(ClientArgs, InsertCountFromPositionsAndZeroInserts) {
  const v1::InsertOverride from_x =
      parse({"submit", "--preset", "one-insert-L30", "--insert-x", "20"}).submit.preset().inserts();
  EXPECT_EQ(from_x.count(), 1u);
  EXPECT_FALSE(from_x.has_diameter());
  EXPECT_FALSE(from_x.has_height());

  const v1::PresetSpec none =
      parse({"submit", "--preset", "two-inserts-L45", "--inserts", "0"}).submit.preset();
  ASSERT_TRUE(none.has_inserts());  // count 0 is "no inserts", not "the preset's"
  EXPECT_EQ(none.inserts().count(), 0u);
}

TEST(ClientArgs, InsertFlagsThatDisagreeAreRefused) {
  EXPECT_EQ(refusal({"submit", "--preset", "p", "--inserts", "1", "--insert-x", "10,20"}),
            "--insert-x: 2 position(s) for --inserts 1");
  EXPECT_EQ(refusal({"submit", "--preset", "p", "--insert-height", "15"}),
            "--insert-height: give the number of inserts with --inserts N (or their --insert-x)");
  EXPECT_EQ(refusal({"submit", "--preset", "p", "--inserts", "0", "--insert-diameter", "5"}),
            "--inserts: 0 means no inserts; drop --insert-diameter, --insert-height and "
            "--insert-x");
}

TEST(ClientArgs, InsertXParsing) {
  EXPECT_EQ(parse_number_list("--insert-x", "1,-2.5,+3e1"), (std::vector<double>{1, -2.5, 30}));
  EXPECT_EQ(refusal({"submit", "--preset", "p", "--insert-x", "12.5,abc"}),
            "--insert-x: expected a number, got 'abc' (item 2 of '12.5,abc')");
  EXPECT_EQ(refusal({"submit", "--preset", "p", "--insert-x", "1,,2"}),
            "--insert-x: empty item (item 2 of '1,,2')");
  EXPECT_EQ(refusal({"submit", "--preset", "p", "--insert-x", "1,"}),
            "--insert-x: empty item (item 2 of '1,')");
  EXPECT_EQ(refusal({"submit", "--preset", "p", "--insert-x", ""}),
            "--insert-x: expected numbers separated by commas, got ''");
}

// Every flag whose value names something refuses an empty value, naming the
// flag and what it expected.
TEST(ClientArgs, EmptyNamesAreRefusedNamingTheFlag) {
  EXPECT_EQ(refusal({"list", "--server", ""}), "--server: expected HOST:PORT, got ''");
  for (const char* flag : {"--tls-ca", "--tls-cert", "--tls-key", "--token-file"})
    EXPECT_EQ(refusal({"list", flag, ""}), std::string(flag) + ": expected a file, got ''");
  EXPECT_EQ(refusal({"submit", "--preset", ""}), "--preset: expected a preset name, got ''");
  EXPECT_EQ(refusal({"watch", "j1", "--snapshot-dir", ""}),
            "--snapshot-dir: expected a directory, got ''");
  EXPECT_EQ(refusal({"fetch", "j1", "-o", ""}), "-o: expected a file name, got ''");
  EXPECT_EQ(refusal({"fetch", "j1", "--output", ""}), "--output: expected a file name, got ''");
  EXPECT_EQ(refusal({"study", "submit", "s", "--scene", ""}),
            "--scene: expected a scene file, got ''");
  EXPECT_EQ(refusal({"suggest-dt", "--preset", "p", "--quantity", ""}),
            "--quantity: expected a quantity name, got ''");
}

TEST(ClientArgs, BadNumbersNameTheFlag) {
  EXPECT_EQ(refusal({"submit", "--preset", "p", "--depth", "abc"}),
            "--depth: expected a number, got 'abc'");
  EXPECT_EQ(refusal({"submit", "--preset", "p", "--depth", "3x"}),
            "--depth: expected a number, got '3x'");
  EXPECT_EQ(refusal({"submit", "--preset", "p", "--depth", ""}),
            "--depth: expected a number, got ''");
  EXPECT_EQ(refusal({"submit", "--preset", "p", "--depth", "-1"}),
            "--depth: expected a number > 0, got '-1'");
  EXPECT_EQ(refusal({"submit", "--preset", "p", "--duration", "0"}),
            "--duration: expected a number > 0, got '0'");
  EXPECT_EQ(refusal({"submit", "--preset", "p", "--duration", "inf"}),
            "--duration: expected a finite number, got 'inf'");
  EXPECT_EQ(refusal({"submit", "--preset", "p", "--depth", "1e999"}),
            "--depth: expected a finite number, got '1e999'");
  EXPECT_EQ(refusal({"submit", "--preset", "p", "--seed", "-3"}),
            "--seed: expected a non-negative integer, got '-3'");
  EXPECT_EQ(refusal({"submit", "--preset", "p", "--seed", "1.5"}),
            "--seed: expected a non-negative integer, got '1.5'");
  EXPECT_EQ(refusal({"submit", "--preset", "p", "--seed", "18446744073709551616"}),
            "--seed: '18446744073709551616' is too large (at most 18446744073709551615)");
  EXPECT_EQ(refusal({"submit", "--preset", "p", "--threads", "0"}),
            "--threads: expected an integer >= 1, got '0'");
  EXPECT_EQ(refusal({"submit", "--preset", "p", "--inserts", "4294967296"}),
            "--inserts: '4294967296' is too large (at most 4294967295)");
  EXPECT_EQ(refusal({"--timeout", "soon", "list"}), "--timeout: expected a number, got 'soon'");
  EXPECT_EQ(refusal({"submit", "--preset", "p", "--depth"}), "--depth: expects a value (B)");
}

TEST(ClientArgs, CommonSubmitOptions) {
  const Invocation inv = parse({"submit",
                                "scene.json",
                                "--request-id",
                                "r-1",
                                "--snapshot-fields",
                                "u_x,large_fraction",
                                "--snapshot-fields",
                                "temperature",
                                "--threads",
                                "4",
                                "--label",
                                "a run",
                                "--bin-size",
                                "2.5",
                                "--average-window",
                                "100",
                                "--watch",
                                "--events",
                                "--snapshot-dir",
                                "snaps"});
  EXPECT_EQ(inv.scene_path, "scene.json");
  EXPECT_FALSE(inv.submit.has_preset());
  EXPECT_EQ(inv.submit.request_id(), "r-1");
  ASSERT_EQ(inv.submit.snapshot_fields_size(), 3);
  EXPECT_EQ(inv.submit.snapshot_fields(1), "large_fraction");
  EXPECT_EQ(inv.submit.snapshot_fields(2), "temperature");
  EXPECT_EQ(inv.submit.threads(), 4u);
  EXPECT_EQ(inv.submit.label(), "a run");
  EXPECT_EQ(inv.submit.measure().bin_size(), 2.5);
  EXPECT_EQ(inv.submit.measure().average_window(), 100.0);
  EXPECT_TRUE(inv.watch_after_submit);
  EXPECT_TRUE(inv.watch.events);
  EXPECT_EQ(inv.watch.snapshot_dir, "snaps");

  const v1::SubmitJobRequest plain = parse({"submit", "scene.json"}).submit;
  EXPECT_EQ(plain.request_id(), "");  // no idempotency unless asked
  EXPECT_FALSE(plain.has_threads());
  EXPECT_FALSE(plain.has_measure());
  EXPECT_EQ(plain.snapshot_fields_size(), 0);
}

TEST(ClientArgs, SceneOrPresetNotBoth) {
  EXPECT_EQ(refusal({"submit"}), "submit: give a scene file or --preset NAME");
  EXPECT_EQ(refusal({"submit", "s.json", "--preset", "no-insert"}),
            "submit: give a scene file or --preset NAME, not both");
  EXPECT_EQ(refusal({"submit", "s.json", "--depth", "3"}),
            "--depth: only with --preset; a scene file says this itself");
  EXPECT_EQ(refusal({"submit", "--inserts", "1"}), "--inserts: only with --preset NAME");
  EXPECT_EQ(refusal({"submit", "a.json", "b.json"}), "submit: unexpected argument 'b.json'");
  EXPECT_EQ(refusal({"submit", "a.json", "--events"}), "--events: only with --watch");
}

TEST(ClientArgs, FlagsBelongToTheirCommands) {
  EXPECT_EQ(refusal({"watch", "j1", "--depth", "3"}), "--depth: not an option of 'watch'");
  EXPECT_EQ(refusal({"get", "j1", "--bogus"}), "--bogus: unknown option of 'get'");
  EXPECT_EQ(refusal({"--depth", "3", "submit"}), "--depth: goes after the command");
  EXPECT_EQ(refusal({"frobnicate"}),
            "unknown command 'frobnicate' (commands: submit, watch, get, list, cancel, delete, "
            "fetch, health, suggest-dt, study)");
  EXPECT_EQ(refusal({}),
            "no command given (commands: submit, watch, get, list, cancel, delete, fetch, health, "
            "suggest-dt, study)");
  EXPECT_EQ(refusal({"watch"}), "watch: missing the job ID");
  EXPECT_EQ(refusal({"cancel", "a", "b"}), "cancel: unexpected argument 'b'");
  EXPECT_EQ(refusal({"list", "--watch"}), "--watch: not an option of 'list'");
  EXPECT_EQ(refusal({"get", "j1", "--json=yes"}), "--json: takes no value");
}

TEST(ClientArgs, ServerFromFlagThenEnvironmentThenDefault) {
  EXPECT_EQ(parse({"list"}).global.server, "127.0.0.1:50051");
  EXPECT_EQ(parse({"list"}, "env:1").global.server, "env:1");
  EXPECT_EQ(parse({"list"}, "").global.server, "127.0.0.1:50051");
  EXPECT_EQ(parse({"--server", "flag:2", "list"}, "env:1").global.server, "flag:2");
  EXPECT_EQ(parse({"list", "--server=after:3"}, "env:1").global.server, "after:3");
  EXPECT_EQ(parse({"list"}).global.timeout_seconds, 10.0);
  EXPECT_EQ(parse({"get", "j", "--timeout", "2.5"}).global.timeout_seconds, 2.5);
}

TEST(ClientArgs, ListFetchAndHelp) {
  const Invocation l =
      parse({"list", "--state", "queued,Running,canceled", "--page-size", "7", "--all"});
  ASSERT_EQ(l.list.states_size(), 3);
  EXPECT_EQ(l.list.states(0), v1::QUEUED);
  EXPECT_EQ(l.list.states(1), v1::RUNNING);
  EXPECT_EQ(l.list.states(2), v1::CANCELLED);
  EXPECT_EQ(l.list.page_size(), 7u);
  EXPECT_TRUE(l.all_pages);
  EXPECT_EQ(refusal({"list", "--state", "done"}),
            "--state: expected queued, running, succeeded, failed or cancelled, got 'done'");

  const Invocation f = parse({"fetch", "j9", "-o", "out.h5", "--file", "average.xdmf"});
  EXPECT_EQ(f.job_id, "j9");
  EXPECT_EQ(f.output_path, "out.h5");
  EXPECT_EQ(f.file, "average.xdmf");
  EXPECT_EQ(parse({"fetch", "j9", "-o", "out.h5", "--file", "h5"}).file, "");
  EXPECT_EQ(refusal({"fetch", "j9"}), "fetch: missing -o FILE");
  EXPECT_EQ(refusal({"fetch", "j9", "-o", "x", "--file", "csv"}),
            "--file: expected h5, xdmf, average.xdmf or summary, got 'csv'");
  EXPECT_EQ(parse({"fetch", "j9", "-o", "s.h5", "--file", "summary"}).file, "summary");
  EXPECT_FALSE(parse({"fetch", "j9", "-o", "s.h5", "--file", "summary"}).frame_fields);
  EXPECT_EQ(*parse({"fetch", "j9", "-o", "s.h5", "--file", "summary", "--frame-fields", "ux,T"})
                 .frame_fields,
            (std::vector<std::string>{"ux", "T"}));
  EXPECT_EQ(refusal({"fetch", "j9", "-o", "s.h5", "--frame-fields", "ux"}),
            "--frame-fields: only with --file summary (the result file holds every field)");
  EXPECT_EQ(refusal({"fetch", "j9", "-o", "s.h5", "--file", "summary", "--frame-fields", "ux,,T"}),
            "--frame-fields: empty item (item 2 of 'ux,,T')");
  // study fetch: unset (the report's counts), "all" (every one) or a list.
  EXPECT_FALSE(parse({"study", "fetch", "paper", "-o", "d"}).frame_fields);
  EXPECT_TRUE(parse({"study", "fetch", "paper", "-o", "d", "--frame-fields", "all"})
                  .frame_fields->empty());
  EXPECT_EQ(*parse({"study", "fetch", "paper", "-o", "d", "--frame-fields", "uy"}).frame_fields,
            (std::vector<std::string>{"uy"}));
  EXPECT_EQ(refusal({"study", "status", "paper", "--frame-fields", "uy"}),
            "--frame-fields: only with 'study fetch'");
  // --partial: a summary as far as a job got, with fetch --file summary and study fetch.
  EXPECT_FALSE(parse({"fetch", "j9", "-o", "s.h5", "--file", "summary"}).partial);
  EXPECT_TRUE(parse({"fetch", "j9", "-o", "s.h5", "--file", "summary", "--partial"}).partial);
  EXPECT_EQ(refusal({"fetch", "j9", "-o", "s.h5", "--partial"}),
            "--partial: only with --file summary (a job's other files are whole only once it has "
            "succeeded)");
  EXPECT_TRUE(parse({"study", "fetch", "paper", "-o", "d", "--partial"}).partial);
  EXPECT_EQ(refusal({"study", "watch", "paper", "--partial"}),
            "--partial: only with 'study fetch'");
  EXPECT_EQ(refusal({"list", "--partial"}), "--partial: not an option of 'list'");

  const Invocation h = parse({"submit", "--preset", "p", "--help"});
  EXPECT_EQ(h.command, Command::kHelp);  // not a submit without a scene
  EXPECT_EQ(h.help_topic, "submit");
  EXPECT_EQ(parse({"help", "list"}).help_topic, "list");
  EXPECT_EQ(parse({"--help"}).help_topic, "");
  EXPECT_NE(help_text().find("7  FAILED_PRECONDITION"), std::string::npos);
  EXPECT_NE(help_text("fetch").find("granflow fetch ID -o FILE"), std::string::npos);
  EXPECT_EQ(refusal({"help", "nope"}),
            "help: unknown command 'nope' (commands: submit, watch, get, list, cancel, delete, "
            "fetch, health, suggest-dt, study)");
}

TEST(ClientArgs, DoubleDashEndsOptions) {
  EXPECT_EQ(parse({"get", "--", "-odd-id"}).job_id, "-odd-id");
}

TEST(ClientSceneJson, TheEngineSceneFilesParse) {
  const char* source = std::getenv("GRANFLOW_SOURCE_DIR");
  ASSERT_NE(source, nullptr) << "GRANFLOW_SOURCE_DIR is set by tests/CMakeLists.txt";
  std::ifstream in(std::string(source) + "/engine/scenes/channel-reduced.json");
  ASSERT_TRUE(in);
  std::stringstream text;
  text << in.rdbuf();
  const v1::Scene scene = scene_from_json(text.str());
  EXPECT_EQ(scene.name(), "no-insert-B3-main");
  EXPECT_EQ(scene.channel().depth(), 3.0);
  ASSERT_EQ(scene.channel().counts_size(), 2);
  EXPECT_EQ(scene.channel().counts(1).count(), 7500u);
}

TEST(ClientSceneJson, MisspeltFieldsAndWrongTypesAreErrors) {
  try {
    scene_from_json(R"({"name": "x", "chanel": {}})");
    FAIL() << "an unknown field was accepted";
  } catch (const SceneJsonError& e) {
    EXPECT_NE(std::string(e.what()).find("chanel"), std::string::npos) << e.what();
  }
  EXPECT_THROW(scene_from_json(R"({"channel": {"depth": "deep"}})"), SceneJsonError);
  EXPECT_THROW(scene_from_json("{"), SceneJsonError);
}

}  // namespace
}  // namespace granflow::client

namespace granflow::client {
TEST(ClientArgs, Health) {
  const Invocation plain = parse({"health"});
  EXPECT_EQ(plain.command, Command::kHealth);
  EXPECT_EQ(plain.health_service, "");
  EXPECT_EQ(parse({"health", "--service", "granflow.v1.Granflow"}).health_service,
            "granflow.v1.Granflow");
  EXPECT_EQ(refusal({"health", "extra"}), "health: unexpected argument 'extra'");
  EXPECT_NE(refusal({"get", "j1", "--service", "x"}), "");  // --service is health's alone
}

TEST(ClientArgs, SuggestDt) {
  const Invocation p = parse({"suggest-dt", "--preset", "no-insert", "--depth", "3", "--quantity",
                              "restitution", "--accuracy", "1e-3"});
  EXPECT_EQ(p.command, Command::kSuggestDt);
  EXPECT_EQ(p.submit.preset().name(), "no-insert");
  EXPECT_EQ(p.submit.preset().depth(), 3.0);
  EXPECT_EQ(p.suggest.quantity(), "restitution");
  EXPECT_EQ(p.suggest.accuracy(), 1e-3);
  const Invocation f = parse({"suggest-dt", "s.json", "--quantity", "uy_profile", "--accuracy=0"});
  EXPECT_EQ(f.scene_path, "s.json");
  EXPECT_EQ(f.suggest.accuracy(), 0.0);  // the server says what is out of range
  EXPECT_EQ(refusal({"suggest-dt", "--preset", "p", "--accuracy", "1e-3"}),
            "suggest-dt: missing --quantity Q");
  EXPECT_EQ(refusal({"suggest-dt", "--preset", "p", "--quantity", "restitution"}),
            "suggest-dt: missing --accuracy E");
  EXPECT_EQ(refusal({"suggest-dt", "--quantity", "restitution", "--accuracy", "1e-3"}),
            "suggest-dt: give a scene file or --preset NAME");
  EXPECT_NE(refusal({"suggest-dt", "--preset", "p", "--quantity", "q", "--accuracy", "abc"}), "");
  EXPECT_NE(refusal({"submit", "--preset", "p", "--quantity", "q"}), "");  // suggest-dt's alone
}
}  // namespace granflow::client
