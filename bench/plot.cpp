#include "plot.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <numeric>
#include <sstream>

#include "bounce/io/atomic_file.hpp"

namespace bounce::bench {

std::vector<std::size_t> pareto_frontier(std::span<const ParetoPoint> points) {
    std::vector<std::size_t> idx;
    for (std::size_t i = 0; i < points.size(); ++i)
        if (std::isfinite(points[i].error) && std::isfinite(points[i].speed)) idx.push_back(i);
    // Error ascending, and for equal errors speed descending: then a point is on the frontier when
    // it is faster than every point before it, or equal to the one that set the best speed.
    std::stable_sort(idx.begin(), idx.end(), [&](std::size_t a, std::size_t b) {
        if (points[a].error != points[b].error) return points[a].error < points[b].error;
        return points[a].speed > points[b].speed;
    });
    std::vector<std::size_t> front;
    for (std::size_t i : idx) {
        const ParetoPoint& p = points[i];
        if (front.empty() || p.speed > points[front.back()].speed ||
            (p.speed == points[front.back()].speed && p.error == points[front.back()].error))
            front.push_back(i);
    }
    return front;
}

namespace {

std::string esc(const std::string& s) {
    std::string o;
    for (char c : s) {
        switch (c) {
            case '&':
                o += "&amp;";
                break;
            case '<':
                o += "&lt;";
                break;
            case '>':
                o += "&gt;";
                break;
            case '"':
                o += "&quot;";
                break;
            default:
                o += c;
        }
    }
    return o;
}

std::string num(double x, const char* f = "%.1f") {
    char buf[64];
    std::snprintf(buf, sizeof buf, f, x);
    return buf;
}

// A step of 1, 2, 2.5 or 5 times a power of ten giving about `ticks` intervals up to `top`.
double nice_step(double top, int ticks) {
    const double raw = top / ticks;
    const double mag = std::pow(10.0, std::floor(std::log10(raw)));
    for (double m : {1.0, 2.0, 2.5, 5.0, 10.0})
        if (m * mag >= raw) return m * mag;
    return 10 * mag;
}

const char* const kPalette[] = {"#1f77b4", "#d62728", "#2ca02c", "#9467bd",
                                "#ff7f0e", "#8c564b", "#e377c2", "#17becf"};

struct Mark {
    std::string label;
    double error = NAN, speed = 0;  // error NAN: not measured (drawn as a line)
    std::string shape;              // circle, square, diamond
    std::string color;
};

}  // namespace

std::string speed_error_svg(const ReflectBenchReport& rep) {
    const std::size_t rays = rep.plot_rays();
    std::vector<Mark> kernels, peers;
    std::vector<std::string> variant_order;
    for (const auto& r : rep.results) {
        if (r.rays != rays) continue;
        auto it = std::find(variant_order.begin(), variant_order.end(), r.variant);
        if (it == variant_order.end()) it = variant_order.insert(variant_order.end(), r.variant);
        const ErrorStats* e = rep.error_of(r.variant, r.layout);
        kernels.push_back(
            {r.variant + " " + r.layout, e ? e->max_angle_deg : NAN, r.kernel_mrays_per_s(),
             "circle", kPalette[std::size_t(it - variant_order.begin()) % std::size(kPalette)]});
    }
    for (const auto& p : rep.peers) {
        if (p.rays != rays || p.name.starts_with("stream-triad")) continue;
        const bool cpp = p.name.starts_with("cpp-openmp");
        const ErrorStats& e = cpp ? rep.cpp_error : rep.numpy_error;
        peers.push_back({p.name, e.measured ? e.max_angle_deg : NAN,
                         double(p.rays) / p.seconds * 1e-6, cpp ? "square" : "diamond",
                         cpp ? "#444444" : "#b8860b"});
    }
    const double roofline_mrays = rep.roofline_bytes_per_s / 36.0 * 1e-6;

    // Scales.
    const double W = 980, H = 620, L = 90, R = W - 250, T = 92, B = H - 70;
    double emin = INFINITY, emax = -INFINITY, smax = roofline_mrays;
    for (const auto* set : {&kernels, &peers})
        for (const auto& m : *set) {
            if (std::isfinite(m.error) && m.error > 0)
                emin = std::min(emin, m.error), emax = std::max(emax, m.error);
            smax = std::max(smax, m.speed);
        }
    if (!std::isfinite(emin)) emin = 1e-6, emax = 1e-5;
    double lo = std::floor(std::log10(emin)), hi = std::ceil(std::log10(emax));
    if (std::log10(emin) - lo < 0.1) lo -= 1;  // keep points off the frame
    if (hi - std::log10(emax) < 0.1) hi += 1;
    if (hi - lo < 2) hi += 1;
    if (!(smax > 0)) smax = 1;
    double ystep = nice_step(smax * 1.08, 6);
    double ytop = std::ceil(smax * 1.08 / ystep) * ystep;
    // The tick loops below step by ystep: a speed so large or so small that the step is not
    // positive and finite, or too fine to advance, gets one unit step instead of looping.
    if (!(ystep > 0 && std::isfinite(ytop) && ytop / ystep < 1000)) ystep = 1, ytop = 1;
    auto X = [&](double err) {
        const double e = err > 0 ? std::log10(err) : lo;
        return L + (e - lo) / (hi - lo) * (R - L);
    };
    auto Y = [&](double s) { return B - s / ytop * (B - T); };

    std::ostringstream o;
    const std::string title =
        "bounce bench reflect: speed against error, " + std::to_string(rays) + " rays";
    o << "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"" << W << "\" height=\"" << H
      << "\" viewBox=\"0 0 " << W << " " << H
      << "\" font-family=\"DejaVu Sans, Helvetica, Arial, sans-serif\" font-size=\"12\">\n"
      << "<title>" << esc(title) << "</title>\n"
      << "<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n"
      << "<text x=\"" << L << "\" y=\"28\" font-size=\"17\" font-weight=\"bold\">" << esc(title)
      << "</text>\n"
      << "<text x=\"" << L << "\" y=\"48\">" << esc(rep.device + " (" + rep.platform + ")")
      << "</text>\n"
      << "<text x=\"" << L << "\" y=\"66\" fill=\"#555\" font-size=\"11\">"
      << esc(rep.date + "; kernels: " + rep.build_options + "; peers: " + rep.peer_build)
      << "</text>\n";

    // Grid, ticks and axes.
    o << "<g id=\"axes\" stroke=\"#ccc\" stroke-width=\"1\">\n";
    for (int d = int(lo); d <= int(hi); ++d) {
        const double x = X(std::pow(10.0, d));
        o << "<line x1=\"" << num(x) << "\" y1=\"" << T << "\" x2=\"" << num(x) << "\" y2=\"" << B
          << "\"/>\n";
        if (d < int(hi))
            for (int m = 2; m <= 9; ++m) {
                const double xm = X(m * std::pow(10.0, d));
                o << "<line x1=\"" << num(xm) << "\" y1=\"" << B << "\" x2=\"" << num(xm)
                  << "\" y2=\"" << B + 4 << "\" stroke=\"#000\"/>\n";
            }
    }
    for (double s = 0; s <= ytop + ystep / 2; s += ystep)
        o << "<line x1=\"" << L << "\" y1=\"" << num(Y(s)) << "\" x2=\"" << R << "\" y2=\""
          << num(Y(s)) << "\"/>\n";
    o << "</g>\n<g stroke=\"#000\" stroke-width=\"1\">\n"
      << "<line x1=\"" << L << "\" y1=\"" << B << "\" x2=\"" << R << "\" y2=\"" << B << "\"/>\n"
      << "<line x1=\"" << L << "\" y1=\"" << T << "\" x2=\"" << L << "\" y2=\"" << B << "\"/>\n";
    for (int d = int(lo); d <= int(hi); ++d)
        o << "<line x1=\"" << num(X(std::pow(10.0, d))) << "\" y1=\"" << B << "\" x2=\""
          << num(X(std::pow(10.0, d))) << "\" y2=\"" << B + 7 << "\"/>\n";
    for (double s = 0; s <= ytop + ystep / 2; s += ystep)
        o << "<line x1=\"" << L - 6 << "\" y1=\"" << num(Y(s)) << "\" x2=\"" << L << "\" y2=\""
          << num(Y(s)) << "\"/>\n";
    o << "</g>\n<g id=\"tick-labels\">\n";
    for (int d = int(lo); d <= int(hi); ++d)
        o << "<text x=\"" << num(X(std::pow(10.0, d))) << "\" y=\"" << B + 22
          << "\" text-anchor=\"middle\">10<tspan dy=\"-6\" font-size=\"9\">" << d
          << "</tspan></text>\n";
    for (double s = 0; s <= ytop + ystep / 2; s += ystep)
        o << "<text x=\"" << L - 10 << "\" y=\"" << num(Y(s) + 4) << "\" text-anchor=\"end\">"
          << num(s, "%g") << "</text>\n";
    o << "<text x=\"" << (L + R) / 2 << "\" y=\"" << H - 22
      << "\" text-anchor=\"middle\">max angle error against the exact reflection, degrees (log "
         "scale; better to the left)</text>\n"
      << "<text transform=\"translate(" << 28 << " " << (T + B) / 2
      << ") rotate(-90)\" text-anchor=\"middle\">kernel Mrays/s, resident buffers (better "
         "up)</text>\n</g>\n";

    // The roofline, and the peers with no measured error, as horizontal lines.
    if (roofline_mrays > 0)  // labelled in the legend, where no point can hide the label
        o << "<line id=\"roofline\" x1=\"" << L << "\" y1=\"" << num(Y(roofline_mrays))
          << "\" x2=\"" << R << "\" y2=\"" << num(Y(roofline_mrays))
          << "\" stroke=\"#888\" stroke-width=\"1.5\" stroke-dasharray=\"6 4\"/>\n";
    for (const auto& p : peers)
        if (!std::isfinite(p.error))
            o << "<g class=\"peer-line\"><line x1=\"" << L << "\" y1=\"" << num(Y(p.speed))
              << "\" x2=\"" << R << "\" y2=\"" << num(Y(p.speed)) << "\" stroke=\"" << p.color
              << "\" stroke-dasharray=\"2 3\"/><text x=\"" << L + 4 << "\" y=\""
              << num(Y(p.speed) - 4) << "\" fill=\"" << p.color << "\" font-size=\"11\">"
              << esc(p.label) << " (error not measured): " << num(p.speed)
              << " Mrays/s</text></g>\n";

    // The Pareto frontier of the kernels: a staircase, each step holding its speed until the next
    // point's error (the best speed available at that error or less).
    std::vector<ParetoPoint> pts;
    for (const auto& k : kernels) pts.push_back({k.error, k.speed});
    const auto front = pareto_frontier(pts);
    if (!front.empty()) {
        o << "<path id=\"pareto-frontier\" fill=\"none\" stroke=\"#2a7\" stroke-width=\"2\" "
             "stroke-opacity=\"0.7\" d=\"";
        for (std::size_t i = 0; i < front.size(); ++i) {
            const ParetoPoint& p = pts[front[i]];
            if (i == 0)
                o << "M" << num(X(p.error)) << " " << num(Y(p.speed));
            else
                o << " H" << num(X(p.error)) << " V" << num(Y(p.speed));
        }
        o << " H" << R << "\"/>\n";
    }

    // Points, then their labels, nudged apart vertically where they would overlap.
    struct Label {
        double x, y, px, py;  // box left and baseline; the point
        std::string text, color;
        double width() const { return 6.4 * double(text.size()); }
    };
    std::vector<Label> labels;
    o << "<g id=\"points\" stroke=\"#000\" stroke-width=\"0.8\">\n";
    for (const auto* set : {&kernels, &peers})
        for (const auto& m : *set) {
            if (!std::isfinite(m.error)) continue;
            const double x = X(m.error), y = Y(m.speed);
            const std::string tip = m.label + ": " + num(m.speed) + " Mrays/s, max angle error " +
                                    num(m.error, "%.3g") + " deg";
            if (m.shape == "circle")
                o << "<circle class=\"variant\" cx=\"" << num(x) << "\" cy=\"" << num(y)
                  << "\" r=\"5.5\" fill=\"" << m.color << "\"><title>" << esc(tip)
                  << "</title></circle>\n";
            // Peers in outline, drawn after the kernels: a kernel at the same point shows through.
            else if (m.shape == "square")
                o << "<rect class=\"peer\" x=\"" << num(x - 7) << "\" y=\"" << num(y - 7)
                  << "\" width=\"14\" height=\"14\" fill=\"none\" stroke=\"" << m.color
                  << "\" stroke-width=\"2\"><title>" << esc(tip) << "</title></rect>\n";
            else
                o << "<polygon class=\"peer\" points=\"" << num(x) << "," << num(y - 9) << " "
                  << num(x + 9) << "," << num(y) << " " << num(x) << "," << num(y + 9) << " "
                  << num(x - 9) << "," << num(y) << "\" fill=\"none\" stroke=\"" << m.color
                  << "\" stroke-width=\"2\"><title>" << esc(tip) << "</title></polygon>\n";
            Label l{x + 10,
                    y + 4,
                    x,
                    y,
                    m.label + " " + num(m.speed, "%.0f"),
                    m.shape == "circle" ? m.color : "#333"};
            if (l.x + l.width() > R) l.x = x - 10 - l.width();  // near the right edge: to the left
            labels.push_back(l);
        }
    o << "</g>\n<g id=\"labels\" font-size=\"11\">\n";
    std::sort(labels.begin(), labels.end(),
              [](const Label& a, const Label& b) { return a.y < b.y; });
    for (std::size_t i = 0; i < labels.size(); ++i) {
        // Each pass only moves label i down; bounded, so that no measured value (a huge or
        // non-finite speed, where adding 13 changes nothing) can keep it looping.
        for (std::size_t pass = 0, moved = 1; moved && pass <= labels.size(); ++pass) {
            moved = 0;
            for (std::size_t j = 0; j < i; ++j) {
                const bool x_overlap = labels[i].x < labels[j].x + labels[j].width() &&
                                       labels[j].x < labels[i].x + labels[i].width();
                if (x_overlap && std::fabs(labels[i].y - labels[j].y) < 13) {
                    labels[i].y = labels[j].y + 13;
                    moved = 1;
                }
            }
        }
        const Label& l = labels[i];
        if (l.y - (l.py + 4) > 3) {
            const bool left = l.x < l.px;
            o << "<line x1=\"" << num(l.px + (left ? -4 : 4)) << "\" y1=\"" << num(l.py + 3)
              << "\" x2=\"" << num(left ? l.x + l.width() + 2 : l.x - 2) << "\" y2=\""
              << num(l.y - 4) << "\" stroke=\"#999\"/>\n";
        }
        o << "<text x=\"" << num(l.x) << "\" y=\"" << num(l.y) << "\" fill=\"" << l.color << "\">"
          << esc(l.text) << "</text>\n";
    }
    o << "</g>\n";

    // Legend.
    const double lx = R + 24;
    double ly = T + 6;
    o << "<g id=\"legend\" font-size=\"11\">\n<text x=\"" << lx << "\" y=\"" << ly
      << "\" font-weight=\"bold\">" << rays << " rays</text>\n";
    ly += 20;
    for (std::size_t i = 0; i < variant_order.size(); ++i, ly += 18)
        o << "<circle cx=\"" << lx + 6 << "\" cy=\"" << ly - 4 << "\" r=\"5.5\" fill=\""
          << kPalette[i % std::size(kPalette)] << "\" stroke=\"#000\" stroke-width=\"0.8\"/>"
          << "<text x=\"" << lx + 18 << "\" y=\"" << ly << "\">" << esc(variant_order[i])
          << " (kernel, aos/soa)</text>\n";
    o << "<rect x=\"" << lx + 1 << "\" y=\"" << ly - 9
      << "\" width=\"10\" height=\"10\" fill=\"none\" stroke=\"#444444\" stroke-width=\"2\"/>"
      << "<text x=\"" << lx + 18 << "\" y=\"" << ly << "\">C++ OpenMP loop (-O3)</text>\n";
    ly += 18;
    o << "<polygon points=\"" << lx + 6 << "," << ly - 11 << " " << lx + 13 << "," << ly - 4 << " "
      << lx + 6 << "," << ly + 3 << " " << lx - 1 << "," << ly - 4
      << "\" fill=\"none\" stroke=\"#b8860b\" stroke-width=\"2\"/>"
      << "<text x=\"" << lx + 18 << "\" y=\"" << ly << "\">NumPy (one thread)</text>\n";
    ly += 18;
    o << "<line x1=\"" << lx - 2 << "\" y1=\"" << ly - 4 << "\" x2=\"" << lx + 14 << "\" y2=\""
      << ly - 4 << "\" stroke=\"#2a7\" stroke-width=\"2\"/><text x=\"" << lx + 18 << "\" y=\"" << ly
      << "\">Pareto frontier (kernels)</text>\n";
    ly += 18;
    o << "<line x1=\"" << lx - 2 << "\" y1=\"" << ly - 4 << "\" x2=\"" << lx + 14 << "\" y2=\""
      << ly - 4 << "\" stroke=\"#888\" stroke-width=\"1.5\" stroke-dasharray=\"6 4\"/><text x=\""
      << lx + 18 << "\" y=\"" << ly << "\">STREAM triad roofline, same run:</text>\n";
    ly += 15;
    o << "<text x=\"" << lx + 18 << "\" y=\"" << ly << "\">"
      << (roofline_mrays > 0 ? num(roofline_mrays, "%.0f") + " Mrays/s at 36 B/ray"
                             : std::string("not measured"))
      << "</text>\n";
    ly += 30;
    const std::string notes[] = {
        "Error: over " + std::to_string(rep.options.accuracy_rays) + " random",
        "unit rays, against long double:",
        "the variant's accuracy model, or",
        "the exact mirror for a variant",
        "without one. Peers: the formula.",
        "Speed: median kernel time from",
        "profiling events after a warm-up."};
    for (const auto& n : notes) {
        o << "<text x=\"" << lx - 2 << "\" y=\"" << ly << "\" fill=\"#555\">" << esc(n)
          << "</text>\n";
        ly += 15;
    }
    o << "</g>\n</svg>\n";
    return o.str();
}

void write_speed_error_svg(const std::filesystem::path& path, const ReflectBenchReport& report) {
    const std::string text = speed_error_svg(report);
    AtomicFile f(path);
    f.write(std::as_bytes(std::span(text)));
    f.commit();
}

}  // namespace bounce::bench
